// The CPU's vector extensions, checked at run time, for the kernels that
// dispatch on them (the tree's packet gather, the footprint gather): each
// SIMD kernel is compiled for its target whatever -march says, and chosen
// only where the CPU running it has the instructions.
#pragma once

namespace lgtsim {

inline bool CpuHasAvx2() { return __builtin_cpu_supports("avx2"); }
// F, BW, VL and DQ: what the AVX-512 kernels use.
inline bool CpuHasAvx512() {
  return __builtin_cpu_supports("avx512f") && __builtin_cpu_supports("avx512bw") &&
         __builtin_cpu_supports("avx512vl") && __builtin_cpu_supports("avx512dq");
}

}  // namespace lgtsim
