// Compiled with -mavx2 -mpopcnt; called only where the CPU has both.
#include <immintrin.h>

#include "hbrb/core/descent_records.h"
#include "hbrb/core/kernels.h"

namespace hbrb::kernels {

namespace {

// Inlined into the descent (DescendRecords) and called alone.
[[gnu::always_inline]] inline std::uint32_t NearestAvx2Inline(const std::uint8_t* query,
                                                              const std::uint8_t* children,
                                                              std::uint32_t count) {
  const __m256i q = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(query));
  // Minimum of (distance << 32 | index): nearest child, ties to the lowest
  // index, without a data-dependent branch.
  std::uint64_t best = ~std::uint64_t{0};
  for (std::uint32_t i = 0; i < count; ++i) {
    const __m256i c = _mm256_loadu_si256(
        reinterpret_cast<const __m256i*>(children + 32 * static_cast<std::size_t>(i)));
    const __m256i x = _mm256_xor_si256(q, c);
    const std::uint64_t distance =
        (_mm_popcnt_u64(static_cast<std::uint64_t>(_mm256_extract_epi64(x, 0))) +
         _mm_popcnt_u64(static_cast<std::uint64_t>(_mm256_extract_epi64(x, 1))) +
         _mm_popcnt_u64(static_cast<std::uint64_t>(_mm256_extract_epi64(x, 2))) +
         _mm_popcnt_u64(static_cast<std::uint64_t>(_mm256_extract_epi64(x, 3))));
    const std::uint64_t key = distance << 32 | i;
    best = key < best ? key : best;
  }
  return static_cast<std::uint32_t>(best);
}

}  // namespace

std::uint32_t NearestAvx2(const std::uint8_t* query, const std::uint8_t* children,
                          std::uint32_t count) {
  return NearestAvx2Inline(query, children, count);
}

void DescendAvx2(const DescentRecords& tree, const std::uint8_t* descriptors, std::size_t n,
                 std::uint32_t* words, std::uint32_t* fv_nodes, int fv_depth) {
  DescendRecords<NearestAvx2Inline>(tree, descriptors, n, words, fv_nodes, fv_depth);
}

}  // namespace hbrb::kernels
