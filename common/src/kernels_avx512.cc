// Compiled with AVX-512 F/VL/BW/VPOPCNTDQ; called only where the CPU has them.
// GCC 12 reports its own _mm512_undefined_* helpers as uninitialised.
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wuninitialized"
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#include <immintrin.h>
#pragma GCC diagnostic pop

#include "kernels.h"

namespace hbrb::kernels {

namespace {

// Distances of two adjacent children: lane 0 and lane 4 of the result hold the
// distance of the first and the second.
inline __m512i PairDistances(__m512i query2, const std::uint8_t* pair) {
  const __m512i c = _mm512_loadu_si512(pair);
  __m512i counts = _mm512_popcnt_epi64(_mm512_xor_si512(query2, c));
  // Sum the four 64-bit counts of each 256-bit half.
  counts = _mm512_add_epi64(counts, _mm512_shuffle_epi32(counts, _MM_PERM_BADC));
  counts = _mm512_add_epi64(counts, _mm512_shuffle_i64x2(counts, counts, _MM_SHUFFLE(2, 3, 0, 1)));
  return counts;
}

}  // namespace

std::uint32_t NearestAvx512(const std::uint8_t* query, const std::uint8_t* children,
                            std::uint32_t count) {
  const __m256i q = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(query));
  const __m512i query2 = _mm512_inserti64x4(_mm512_castsi256_si512(q), q, 1);
  std::uint32_t best = 0;
  std::int64_t best_distance = 257;
  std::uint32_t i = 0;
  alignas(64) std::int64_t lanes[8];
  for (; i + 2 <= count; i += 2) {
    _mm512_store_si512(lanes, PairDistances(query2, children + 32 * static_cast<std::size_t>(i)));
    if (lanes[0] < best_distance) {
      best_distance = lanes[0];
      best = i;
    }
    if (lanes[4] < best_distance) {
      best_distance = lanes[4];
      best = i + 1;
    }
  }
  if (i < count) {
    const __m256i c = _mm256_loadu_si256(
        reinterpret_cast<const __m256i*>(children + 32 * static_cast<std::size_t>(i)));
    const __m256i counts = _mm256_popcnt_epi64(_mm256_xor_si256(q, c));
    alignas(32) std::int64_t partial[4];
    _mm256_store_si256(reinterpret_cast<__m256i*>(partial), counts);
    const std::int64_t distance = partial[0] + partial[1] + partial[2] + partial[3];
    if (distance < best_distance) best = i;
  }
  return best;
}

}  // namespace hbrb::kernels
