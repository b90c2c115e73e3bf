// The one sort of a transform's (high << 32 | feature) keys, by word for the
// bag of words and by node for the FeatureVector.
#pragma once

#include <algorithm>
#include <bit>
#include <cstddef>
#include <cstdint>
#include <vector>

namespace hbrb {

namespace internal {

inline constexpr int kMaxDigitBits = 11;

// The passes of SortKeys, kPasses digits of digit_bits (at most kMaxDigitBits) bits from
// the lowest; kPasses is a constant so that the histograms are counted and the
// keys moved without a loop over the passes.
template <int kPasses>
void RadixSortKeys(int digit_bits, std::vector<std::uint64_t>* keys,
                   std::vector<std::uint64_t>* scratch) {
  const std::size_t n = keys->size();
  const std::uint32_t buckets = 1u << digit_bits;
  const std::uint32_t mask = buckets - 1;
  std::uint32_t count[kPasses][(1u << kMaxDigitBits) + 1];
  for (int p = 0; p < kPasses; ++p) std::fill_n(count[p], buckets + 1, 0u);
  for (const std::uint64_t key : *keys) {
    const auto high = static_cast<std::uint32_t>(key >> 32);
    for (int p = 0; p < kPasses; ++p) ++count[p][((high >> (p * digit_bits)) & mask) + 1];
  }
  scratch->resize(n);
  std::uint64_t* from = keys->data();
  std::uint64_t* to = scratch->data();
  for (int p = 0; p < kPasses; ++p) {
    std::uint32_t* offset = count[p];
    // A digit that every key shares leaves the order as it is.
    bool shared = false;
    for (std::uint32_t d = 0; d < buckets; ++d) {
      shared |= offset[d + 1] == n;
      offset[d + 1] += offset[d];
    }
    if (shared) continue;
    const int shift = 32 + p * digit_bits;
    for (std::size_t i = 0; i < n; ++i) {
      const std::uint64_t key = from[i];
      to[offset[(key >> shift) & mask]++] = key;
    }
    std::swap(from, to);
  }
  if (from != keys->data()) keys->swap(*scratch);
}

}  // namespace internal

// Sorts (high << 32 | feature) keys, whose high parts are at most max_high
// and which are already in feature order, by their high parts: an LSD radix
// sort of digits of at most 11 bits, as few passes as max_high needs or, for
// few keys, more passes of fewer buckets; every pass's histogram counted in
// one scan. Stable, so features stay ascending within a high part; a pass
// whose digit is the same for every key is skipped. At most 2^32 - 1 keys
// (features are numbered in 32 bits; the counts are too).
inline void SortKeys(std::uint32_t max_high, std::vector<std::uint64_t>* keys,
                     std::vector<std::uint64_t>* scratch) {
  const std::size_t n = keys->size();
  if (n < 64) {
    // The keys are distinct (their low halves are), so any sort is stable.
    std::sort(keys->begin(), keys->end());
    return;
  }
  constexpr int kMaxDigitBits = internal::kMaxDigitBits;
  constexpr int kMaxPasses = 4;
  const int bits = std::bit_width(max_high);
  if (bits == 0) return;
  // A pass costs about two touches per key and three per bucket (clearing,
  // the prefix sum and its check for a shared digit): few keys take more
  // passes of fewer buckets.
  int passes = 0;
  std::size_t best_cost = 0;
  for (int p = (bits + kMaxDigitBits - 1) / kMaxDigitBits; p <= std::min(kMaxPasses, bits); ++p) {
    const std::size_t cost =
        static_cast<std::size_t>(p) * (2 * n + 3 * (std::size_t{1} << ((bits + p - 1) / p)));
    if (passes == 0 || cost < best_cost) {
      passes = p;
      best_cost = cost;
    }
  }
  const int digit_bits = (bits + passes - 1) / passes;
  switch (passes) {
    case 1:
      return internal::RadixSortKeys<1>(digit_bits, keys, scratch);
    case 2:
      return internal::RadixSortKeys<2>(digit_bits, keys, scratch);
    case 3:
      return internal::RadixSortKeys<3>(digit_bits, keys, scratch);
    default:
      return internal::RadixSortKeys<4>(digit_bits, keys, scratch);
  }
}

}  // namespace hbrb
