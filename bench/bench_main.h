// main() of the benchmarks that run the renderer or the whole loop: the same mallopt
// setting as softservo_main.cc (OSMesa's llvmpipe otherwise loses ~10 ms a frame to
// glibc returning memory), then Google Benchmark.
#pragma once

#include <benchmark/benchmark.h>
#include <malloc.h>

inline int SoftservoBenchMain(int argc, char** argv) {
  mallopt(M_MMAP_THRESHOLD, 256 * 1024 * 1024);
  mallopt(M_TRIM_THRESHOLD, 512 * 1024 * 1024);
  benchmark::Initialize(&argc, argv);
  if (benchmark::ReportUnrecognizedArguments(argc, argv)) return 1;
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  return 0;
}
