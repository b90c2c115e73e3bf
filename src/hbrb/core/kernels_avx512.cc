// Compiled with AVX-512 F/VL/BW/VPOPCNTDQ; called only where the CPU has them.
// GCC 12 reports its own _mm512_undefined_* helpers as uninitialised.
#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wuninitialized"
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#endif
#include <immintrin.h>
#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC diagnostic pop
#endif

#include "hbrb/core/descent_records.h"
#include "hbrb/core/kernels.h"

namespace hbrb::kernels {

namespace {

// Any number of children, two per 512-bit register. Each child's distance is
// formed in lanes 0 and 4 as a key (distance << 32 | index); the minimum key
// is the nearest child with ties to the lowest index, found without branches.
[[gnu::always_inline]] inline std::uint32_t NearestByPairs(__m512i query2,
                                                           const std::uint8_t* children,
                                                           std::uint32_t count) {
  // Index of the first child of the pair in lane 0, of the second in lane 4.
  __m512i index = _mm512_set_epi64(0, 0, 0, 1, 0, 0, 0, 0);
  const __m512i step = _mm512_set1_epi64(2);
  __m512i best = _mm512_set1_epi64(-1);
  const __mmask8 both = 0x11;
  for (std::uint32_t i = 0; i < count; i += 2) {
    const bool pair = i + 1 < count;
    const __m512i c =
        pair ? _mm512_loadu_si512(children + 32 * static_cast<std::size_t>(i))
             : _mm512_maskz_loadu_epi64(0x0F, children + 32 * static_cast<std::size_t>(i));
    __m512i counts = _mm512_popcnt_epi64(_mm512_xor_si512(query2, c));
    counts = _mm512_add_epi64(counts, _mm512_shuffle_epi32(counts, _MM_PERM_BADC));
    counts =
        _mm512_add_epi64(counts, _mm512_shuffle_i64x2(counts, counts, _MM_SHUFFLE(2, 3, 0, 1)));
    const __m512i keys = _mm512_or_si512(_mm512_slli_epi64(counts, 32), index);
    best = _mm512_mask_min_epu64(best, pair ? both : __mmask8{0x01}, best, keys);
    index = _mm512_add_epi64(index, step);
  }
  return static_cast<std::uint32_t>(_mm512_reduce_min_epu64(best) & 0xFFFFFFFFu);
}

// Sums each half (lanes 0-3, lanes 4-7) of a register into every lane of it.
[[gnu::always_inline]] inline __m512i SumHalves(__m512i v) {
  v = _mm512_add_epi64(v, _mm512_shuffle_epi32(v, _MM_PERM_BADC));
  return _mm512_add_epi64(v, _mm512_shuffle_i64x2(v, v, _MM_SHUFFLE(2, 3, 0, 1)));
}

// At most 16 children, the usual node, in kPairs = ceil(count / 2) registers
// of two children each (the last one half empty for an odd count). The
// popcounts of four pairs share one register as 16-bit fields (a child's
// distance is at most 256, so no field overflows), so that one pair of
// shuffle-adds sums eight children; the distances are then gathered in child
// order as 16-bit keys (distance << 4 | index), whose minimum is the nearest
// child with ties to the lowest index. kPairs is a constant so that the loads
// and sums of a node are straight-line code.
template <std::uint32_t kPairs>
[[gnu::always_inline]] inline std::uint32_t NearestOfPairs(__m512i query2,
                                                           const std::uint8_t* children,
                                                           std::uint32_t count) {
  static_assert(kPairs >= 1 && kPairs <= 8);
  __m512i x[8];
  for (std::uint32_t p = 0; p < 8; ++p) {
    if (p + 1 < kPairs) {
      x[p] = _mm512_popcnt_epi64(
          _mm512_xor_si512(query2, _mm512_loadu_si512(children + 64 * std::size_t{p})));
    } else if (p + 1 == kPairs) {
      const __mmask8 lanes = (count & 1) != 0 ? 0x0F : 0xFF;
      x[p] = _mm512_popcnt_epi64(_mm512_xor_si512(
          query2, _mm512_maskz_loadu_epi64(lanes, children + 64 * std::size_t{p})));
    } else {
      x[p] = _mm512_setzero_si512();
    }
  }
  // Word w of qword 0 of packed[h] is the distance of child 8h + 2w, of qword 4
  // that of child 8h + 2w + 1.
  const __m512i low = SumHalves(
      _mm512_or_si512(_mm512_or_si512(x[0], _mm512_slli_epi64(x[1], 16)),
                      _mm512_or_si512(_mm512_slli_epi64(x[2], 32), _mm512_slli_epi64(x[3], 48))));
  const __m512i high =
      kPairs <= 4 ? _mm512_setzero_si512()
                  : SumHalves(_mm512_or_si512(
                        _mm512_or_si512(x[4], _mm512_slli_epi64(x[5], 16)),
                        _mm512_or_si512(_mm512_slli_epi64(x[6], 32), _mm512_slli_epi64(x[7], 48))));
  // Word i of the result: child i's distance (indices 32.. name `high`).
  const __m512i order = _mm512_set_epi16(0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 51, 35, 50,
                                         34, 49, 33, 48, 32, 19, 3, 18, 2, 17, 1, 16, 0);
  const __m512i distances = _mm512_permutex2var_epi16(low, order, high);
  const __m512i lanes = _mm512_set_epi16(0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 15, 14, 13,
                                         12, 11, 10, 9, 8, 7, 6, 5, 4, 3, 2, 1, 0);
  const __m512i keys = _mm512_or_si512(_mm512_slli_epi16(distances, 4), lanes);
  const __mmask32 valid = (__mmask32{1} << count) - 1;
  const __m256i live =
      _mm512_castsi512_si256(_mm512_mask_mov_epi16(_mm512_set1_epi16(-1), valid, keys));
  const __m128i eight =
      _mm_min_epu16(_mm256_castsi256_si128(live), _mm256_extracti128_si256(live, 1));
  return static_cast<std::uint32_t>(_mm_cvtsi128_si32(_mm_minpos_epu16(eight))) & 15u;
}

[[gnu::always_inline]] inline std::uint32_t NearestUpTo16(__m512i query2,
                                                          const std::uint8_t* children,
                                                          std::uint32_t count) {
  const std::uint32_t pairs = (count + 1) / 2;
  // A node of 9 or 10 children, nearly every node of a k = 10 tree, takes a
  // branch of its own, cheaper than the switch's indirect jump.
  if (pairs == 5) return NearestOfPairs<5>(query2, children, count);
  switch (pairs) {
    case 1:
      return NearestOfPairs<1>(query2, children, count);
    case 2:
      return NearestOfPairs<2>(query2, children, count);
    case 3:
      return NearestOfPairs<3>(query2, children, count);
    case 4:
      return NearestOfPairs<4>(query2, children, count);
    case 5:
      return NearestOfPairs<5>(query2, children, count);
    case 6:
      return NearestOfPairs<6>(query2, children, count);
    case 7:
      return NearestOfPairs<7>(query2, children, count);
    default:
      return NearestOfPairs<8>(query2, children, count);
  }
}

// Inlined into the descent (DescendRecords) and called alone.
[[gnu::always_inline]] inline std::uint32_t NearestAvx512Inline(const std::uint8_t* query,
                                                                const std::uint8_t* children,
                                                                std::uint32_t count) {
  const __m512i query2 =
      _mm512_broadcast_i64x4(_mm256_loadu_si256(reinterpret_cast<const __m256i*>(query)));
  return count <= 16 ? NearestUpTo16(query2, children, count)
                     : NearestByPairs(query2, children, count);
}

}  // namespace

std::uint32_t NearestAvx512(const std::uint8_t* query, const std::uint8_t* children,
                            std::uint32_t count) {
  return NearestAvx512Inline(query, children, count);
}

std::uint32_t NearestAvx512ByPairs(const std::uint8_t* query, const std::uint8_t* children,
                                   std::uint32_t count) {
  const __m256i q = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(query));
  return NearestByPairs(_mm512_inserti64x4(_mm512_castsi256_si512(q), q, 1), children, count);
}

void DescendAvx512(const DescentRecords& tree, const std::uint8_t* descriptors, std::size_t n,
                   std::uint32_t* words, std::uint32_t* fv_nodes, int fv_depth) {
  DescendRecords<NearestAvx512Inline>(tree, descriptors, n, words, fv_nodes, fv_depth);
}

}  // namespace hbrb::kernels
