// Run-time choice of the SIMD level used by the hot loops.
#pragma once

#include <cstdint>
#include <string>

namespace hbrb {

enum class SimdLevel : int {
  kScalar = 0,  // Portable C++; the reference every other level must equal.
  kAvx2 = 1,    // AVX2 with POPCNT.
  kAvx512 = 2,  // AVX-512 F/VL/BW with VPOPCNTDQ.
  kBest = 100,  // The best level this CPU supports (or HBRB_SIMD, see below).
};

// The best level the running CPU and OS support. The environment variable
// HBRB_SIMD=scalar|avx2|avx512 lowers it (never raises it past the CPU).
SimdLevel DetectSimdLevel();
// kBest resolved to DetectSimdLevel(); a level the CPU lacks is lowered to one
// it has.
SimdLevel ResolveSimdLevel(SimdLevel level);
bool CpuSupports(SimdLevel level);
const char* SimdLevelName(SimdLevel level);

}  // namespace hbrb
