// Compiled with -mavx2 -mpopcnt; called only where the CPU has both.
#include <immintrin.h>

#include "hbrb/core/descent_records.h"
#include "hbrb/core/kernels.h"

namespace hbrb::kernels {

namespace {

// Any number of children, one at a time: the popcounts of a child's four
// quadwords summed in scalar registers, the minimum key (distance << 32 |
// index) the nearest child with ties to the lowest index.
[[gnu::always_inline]] inline std::uint32_t NearestByChild(__m256i q, const std::uint8_t* children,
                                                           std::uint32_t count) {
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

// At most 16 children, the usual node, all in vector registers. A child's
// bytes are counted by nibble lookups (vpshufb) and summed per quadword
// (vpsadbw, at most 64 each); four children's quadword sums share one register
// as 16-bit fields, and one transpose-add of four such registers gives the 16
// distances in child order as 16-bit words. Their keys (distance << 4 | index)
// are reduced by phminposuw, so ties go to the lowest index.
[[gnu::always_inline]] inline std::uint32_t NearestUpTo16(__m256i q, const std::uint8_t* children,
                                                          std::uint32_t count) {
  const __m256i nibble_counts = _mm256_setr_epi8(0, 1, 1, 2, 1, 2, 2, 3, 1, 2, 2, 3, 2, 3, 3, 4, 0,
                                                 1, 1, 2, 1, 2, 2, 3, 1, 2, 2, 3, 2, 3, 3, 4);
  const __m256i low_nibbles = _mm256_set1_epi8(0x0F);
  const __m256i zero = _mm256_setzero_si256();
  // sums[i]: quadword l holds the popcount of quadword l of child i.
  __m256i sums[16];
#pragma GCC unroll 16
  for (std::uint32_t i = 0; i < 16; ++i) {
    if (i < count) {
      const __m256i x = _mm256_xor_si256(q, _mm256_loadu_si256(reinterpret_cast<const __m256i*>(
                                                children + 32 * static_cast<std::size_t>(i))));
      const __m256i bytes = _mm256_add_epi8(
          _mm256_shuffle_epi8(nibble_counts, _mm256_and_si256(x, low_nibbles)),
          _mm256_shuffle_epi8(nibble_counts,
                              _mm256_and_si256(_mm256_srli_epi16(x, 4), low_nibbles)));
      sums[i] = _mm256_sad_epu8(bytes, zero);
    } else {
      sums[i] = zero;
    }
  }
  // packed[g]: quadword l holds in word f the popcount of quadword l of child
  // 4g + f.
  __m256i packed[4];
#pragma GCC unroll 4
  for (std::uint32_t g = 0; g < 4; ++g) {
    packed[g] =
        _mm256_or_si256(_mm256_or_si256(sums[4 * g], _mm256_slli_epi64(sums[4 * g + 1], 16)),
                        _mm256_or_si256(_mm256_slli_epi64(sums[4 * g + 2], 32),
                                        _mm256_slli_epi64(sums[4 * g + 3], 48)));
  }
  // Sum each packed[g]'s four quadwords into quadword g of one register: its
  // word 4g + f is then child 4g + f's distance.
  const __m256i u = _mm256_add_epi64(_mm256_unpacklo_epi64(packed[0], packed[1]),
                                     _mm256_unpackhi_epi64(packed[0], packed[1]));
  const __m256i v = _mm256_add_epi64(_mm256_unpacklo_epi64(packed[2], packed[3]),
                                     _mm256_unpackhi_epi64(packed[2], packed[3]));
  const __m256i distances = _mm256_add_epi64(_mm256_permute2x128_si256(u, v, 0x20),
                                             _mm256_permute2x128_si256(u, v, 0x31));
  const __m256i lanes = _mm256_setr_epi16(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15);
  const __m256i absent =
      _mm256_cmpgt_epi16(lanes, _mm256_set1_epi16(static_cast<short>(count - 1)));
  const __m256i keys =
      _mm256_or_si256(_mm256_or_si256(_mm256_slli_epi16(distances, 4), lanes), absent);
  const __m128i eight =
      _mm_min_epu16(_mm256_castsi256_si128(keys), _mm256_extracti128_si256(keys, 1));
  return static_cast<std::uint32_t>(_mm_cvtsi128_si32(_mm_minpos_epu16(eight))) & 15u;
}

// Inlined into the descent (DescendRecords) and called alone.
[[gnu::always_inline]] inline std::uint32_t NearestAvx2Inline(const std::uint8_t* query,
                                                              const std::uint8_t* children,
                                                              std::uint32_t count) {
  const __m256i q = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(query));
  return count <= 16 ? NearestUpTo16(q, children, count) : NearestByChild(q, children, count);
}

}  // namespace

std::uint32_t NearestAvx2(const std::uint8_t* query, const std::uint8_t* children,
                          std::uint32_t count) {
  return NearestAvx2Inline(query, children, count);
}

std::uint32_t NearestAvx2ByChild(const std::uint8_t* query, const std::uint8_t* children,
                                 std::uint32_t count) {
  return NearestByChild(_mm256_loadu_si256(reinterpret_cast<const __m256i*>(query)), children,
                        count);
}

void DescendAvx2(const DescentRecords& tree, const std::uint8_t* descriptors, std::size_t n,
                 std::uint32_t* words, std::uint32_t* fv_nodes, int fv_depth) {
  DescendRecords<NearestAvx2Inline>(tree, descriptors, n, words, fv_nodes, fv_depth);
}

}  // namespace hbrb::kernels
