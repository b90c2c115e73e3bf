#include "hbrb/util/simd.h"

#include <cstdlib>
#include <cstring>

namespace hbrb {

bool CpuSupports(SimdLevel level) {
  switch (level) {
    case SimdLevel::kScalar:
      return true;
    case SimdLevel::kAvx2:
      return __builtin_cpu_supports("avx2") && __builtin_cpu_supports("popcnt") &&
             __builtin_cpu_supports("bmi2");
    case SimdLevel::kAvx512:
      return CpuSupports(SimdLevel::kAvx2) && __builtin_cpu_supports("avx512f") &&
             __builtin_cpu_supports("avx512vl") && __builtin_cpu_supports("avx512bw") &&
             __builtin_cpu_supports("avx512vpopcntdq");
    case SimdLevel::kBest:
      return true;
  }
  return false;
}

namespace {
SimdLevel ComputeBestLevel() {
  SimdLevel best = SimdLevel::kScalar;
  if (CpuSupports(SimdLevel::kAvx512)) {
    best = SimdLevel::kAvx512;
  } else if (CpuSupports(SimdLevel::kAvx2)) {
    best = SimdLevel::kAvx2;
  }
  if (const char* requested = std::getenv("HBRB_SIMD")) {
    SimdLevel cap = best;
    if (std::strcmp(requested, "scalar") == 0) cap = SimdLevel::kScalar;
    if (std::strcmp(requested, "avx2") == 0) cap = SimdLevel::kAvx2;
    if (static_cast<int>(cap) < static_cast<int>(best)) best = cap;
  }
  return best;
}
}  // namespace

SimdLevel DetectSimdLevel() {
  static const SimdLevel level = ComputeBestLevel();
  return level;
}

SimdLevel ResolveSimdLevel(SimdLevel level) {
  if (level == SimdLevel::kBest) return DetectSimdLevel();
  while (!CpuSupports(level)) level = static_cast<SimdLevel>(static_cast<int>(level) - 1);
  return level;
}

const char* SimdLevelName(SimdLevel level) {
  switch (level) {
    case SimdLevel::kScalar:
      return "scalar";
    case SimdLevel::kAvx2:
      return "avx2";
    case SimdLevel::kAvx512:
      return "avx512";
    case SimdLevel::kBest:
      return "best";
  }
  return "unknown";
}

}  // namespace hbrb
