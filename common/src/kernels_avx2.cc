// Compiled with -mavx2 -mpopcnt; called only where the CPU has both.
#include <immintrin.h>

#include "kernels.h"

namespace hbrb::kernels {

std::uint32_t NearestAvx2(const std::uint8_t* query, const std::uint8_t* children,
                          std::uint32_t count) {
  const __m256i q = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(query));
  std::uint32_t best = 0;
  int best_distance = 257;
  for (std::uint32_t i = 0; i < count; ++i) {
    const __m256i c = _mm256_loadu_si256(
        reinterpret_cast<const __m256i*>(children + 32 * static_cast<std::size_t>(i)));
    const __m256i x = _mm256_xor_si256(q, c);
    const int distance =
        static_cast<int>(_mm_popcnt_u64(static_cast<std::uint64_t>(_mm256_extract_epi64(x, 0))) +
                         _mm_popcnt_u64(static_cast<std::uint64_t>(_mm256_extract_epi64(x, 1))) +
                         _mm_popcnt_u64(static_cast<std::uint64_t>(_mm256_extract_epi64(x, 2))) +
                         _mm_popcnt_u64(static_cast<std::uint64_t>(_mm256_extract_epi64(x, 3))));
    if (distance < best_distance) {
      best_distance = distance;
      best = i;
    }
  }
  return best;
}

}  // namespace hbrb::kernels
