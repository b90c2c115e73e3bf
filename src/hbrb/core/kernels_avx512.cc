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

// Two children per 512-bit register. Each child's distance is formed in
// lanes 0 and 4 as a key (distance << 32 | index); the minimum key is the
// nearest child with ties to the lowest index, found without branches.
namespace {

// Inlined into the descent (DescendRecords) and called alone.
[[gnu::always_inline]] inline std::uint32_t NearestAvx512Inline(const std::uint8_t* query,
                                                                const std::uint8_t* children,
                                                                std::uint32_t count) {
  const __m256i q = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(query));
  const __m512i query2 = _mm512_inserti64x4(_mm512_castsi256_si512(q), q, 1);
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

}  // namespace

std::uint32_t NearestAvx512(const std::uint8_t* query, const std::uint8_t* children,
                            std::uint32_t count) {
  return NearestAvx512Inline(query, children, count);
}

void DescendAvx512(const DescentRecords& tree, const std::uint8_t* descriptors, std::size_t n,
                   std::uint32_t* words, std::uint32_t* fv_nodes, int fv_depth) {
  DescendRecords<NearestAvx512Inline>(tree, descriptors, n, words, fv_nodes, fv_depth);
}

}  // namespace hbrb::kernels
