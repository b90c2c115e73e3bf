#include <array>
#include <bit>
#include <cstring>

#include "hbrb/core/descent_records.h"
#include "hbrb/core/kernels.h"
#include "hbrb/core/types.h"

namespace hbrb::kernels {

namespace {

// Inlined into the descent (DescendRecords) and called alone.
[[gnu::always_inline]] inline std::uint32_t NearestScalarInline(const std::uint8_t* query,
                                                                const std::uint8_t* children,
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

}  // namespace

std::uint32_t NearestScalar(const std::uint8_t* query, const std::uint8_t* children,
                            std::uint32_t count) {
  return NearestScalarInline(query, children, count);
}

void DescendScalar(const DescentRecords& tree, const std::uint8_t* descriptors, std::size_t n,
                   std::uint32_t* words, std::uint32_t* fv_nodes, int fv_depth) {
  DescendRecords<NearestScalarInline>(tree, descriptors, n, words, fv_nodes, fv_depth);
}

KernelSet KernelsFor(SimdLevel level) {
  switch (ResolveSimdLevel(level)) {
    case SimdLevel::kAvx512:
      return {NearestAvx512, DescendAvx512, NearestAvx512ByPairs};
    case SimdLevel::kAvx2:
      return {NearestAvx2, DescendAvx2, NearestAvx2ByChild};
    default:
      return {NearestScalar, DescendScalar, NearestScalar};
  }
}

}  // namespace hbrb::kernels
