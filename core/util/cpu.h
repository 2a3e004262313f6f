// The one CPU probe of the tree: whether this CPU runs the AVX2 code paths (functions
// compiled with __attribute__((target("avx2"))), dispatched at run time; the build has
// no -march). Header-only, std only.
#pragma once

namespace softservo {

// Probed once (the static is shared by every translation unit: inline function).
inline bool CpuHasAvx2() {
#if defined(__x86_64__) && (defined(__GNUC__) || defined(__clang__))
  static const bool avx2 = __builtin_cpu_supports("avx2");
  return avx2;
#else
  return false;
#endif
}

}  // namespace softservo
