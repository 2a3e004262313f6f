# Google Benchmark programs (SOFTSERVO_BUILD_BENCH). Run single-core, e.g.
#   taskset -c 1 ./bench/bench_msm --benchmark_min_time=1
find_package(benchmark REQUIRED)

add_executable(bench_msm bench_msm.cc)
target_link_libraries(bench_msm PRIVATE softservo::model softservo::io benchmark::benchmark_main)

add_executable(bench_render bench_render.cc)
target_link_libraries(bench_render PRIVATE softservo::render softservo::sim softservo::io benchmark::benchmark)
