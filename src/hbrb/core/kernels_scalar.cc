#include <array>
#include <bit>
#include <cstring>

#include "hbrb/core/kernels.h"
#include "hbrb/core/types.h"

namespace hbrb::kernels {

std::uint32_t NearestScalar(const std::uint8_t* query, const std::uint8_t* children,
                            std::uint32_t count) {
  std::uint32_t best = 0;
  int best_distance = 257;
  for (std::uint32_t i = 0; i < count; ++i) {
    const int distance = HammingDistance(query, children + kDescriptorBytes * std::size_t{i});
    if (distance < best_distance) {
      best_distance = distance;
      best = i;
    }
  }
  return best;
}

NearestFn NearestFor(SimdLevel level) {
  switch (ResolveSimdLevel(level)) {
    case SimdLevel::kAvx512:
      return NearestAvx512;
    case SimdLevel::kAvx2:
      return NearestAvx2;
    default:
      return NearestScalar;
  }
}

}  // namespace hbrb::kernels
