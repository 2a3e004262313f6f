# Google Benchmark programs (SOFTSERVO_BUILD_BENCH). Run single-core, e.g.
#   taskset -c 1 ./bench/bench_msm --benchmark_min_time=1
find_package(benchmark REQUIRED)

add_executable(bench_msm bench_msm.cc)
target_link_libraries(bench_msm PRIVATE softservo::test_support softservo::io benchmark::benchmark_main)

add_executable(bench_perception bench_perception.cc)
target_link_libraries(bench_perception PRIVATE softservo::perception benchmark::benchmark_main)
add_executable(bench_correction bench_correction.cc)
target_link_libraries(bench_correction PRIVATE softservo::correction softservo::io benchmark::benchmark_main)
add_executable(bench_render bench_render.cc)
target_link_libraries(bench_render PRIVATE softservo::render softservo::sim softservo::io benchmark::benchmark)
add_executable(bench_video bench_video.cc)
target_link_libraries(bench_video PRIVATE softservo::video benchmark::benchmark_main)
add_executable(bench_loop bench_loop.cc)
target_link_libraries(bench_loop PRIVATE softservo::experiment benchmark::benchmark)
target_compile_definitions(bench_loop PRIVATE SOFTSERVO_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
# `softservo plan` on L-F (docs/plan.md; the work counts beside the time)
add_executable(bench_plan bench_plan.cc)
target_link_libraries(bench_plan PRIVATE softservo::experiment benchmark::benchmark_main)
target_compile_definitions(bench_plan PRIVATE SOFTSERVO_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
