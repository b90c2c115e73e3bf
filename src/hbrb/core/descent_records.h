// The descent records of a tree (docs/algorithms.md, section 1, Layout) and
// the descent over them, written once and compiled into each SIMD level's
// kernel file, where the level's nearest-child kernel inlines into it.
#pragma once

#include <algorithm>
#include <cstddef>
#include <cstdint>
#include <cstring>

#include "hbrb/core/kernels.h"

namespace hbrb::kernels {

// A link with this bit set is a leaf; the other bits are its word id.
inline constexpr std::uint32_t kLeafBit = 0x80000000u;

// A block of c children has a record of DescriptorLines(c) lines of the
// children's descriptors, then TableLines(c) lines of
//   u32 first_slot; u32 link[c]; u8 children[c];
// where link[j] is kLeafBit | word for a leaf and otherwise the line of the
// child's own record, and children[j] the child's number of children.
inline std::uint32_t DescriptorLines(std::uint32_t c) { return (c + 1) / 2; }
inline std::uint32_t TableLines(std::uint32_t c) { return (4 + 5 * c + 63) / 64; }
inline std::uint32_t RecordLines(std::uint32_t c) { return DescriptorLines(c) + TableLines(c); }
// Byte offsets in the table of a block of c children.
inline std::size_t LinkOffset(std::uint32_t j) { return 4 + 4 * std::size_t{j}; }
inline std::size_t ChildrenOffset(std::uint32_t c, std::uint32_t j) {
  return 4 + 4 * std::size_t{c} + j;
}

// Fetches the lines of a record ahead of its use. The record of a node of 9
// or 10 children (6 lines), nearly every node of a k = 10 tree, takes a run of
// prefetches without a branch; a loop's exit, whose trip count varies from
// node to node, cost a fifth of a cached descent in mispredictions, and a jump
// table into such a run was no better than the loop.
[[gnu::always_inline]] inline void PrefetchRecord(const std::uint8_t* record, std::uint32_t lines) {
  if (lines == 6) {
    __builtin_prefetch(record);
    __builtin_prefetch(record + 64);
    __builtin_prefetch(record + 2 * 64);
    __builtin_prefetch(record + 3 * 64);
    __builtin_prefetch(record + 4 * 64);
    __builtin_prefetch(record + 5 * 64);
  } else {
    for (std::uint32_t line = 0; line < lines; ++line) __builtin_prefetch(record + 64 * line);
  }
}

// Descriptors descend in groups, one level at a time: each descriptor's next
// record is prefetched as soon as its nearest child is known, so that the
// misses of the whole group are in flight while the others compute. kWithFv
// is a constant so that a bag of words alone carries no FeatureVector work.
template <std::uint32_t (*Nearest)(const std::uint8_t*, const std::uint8_t*, std::uint32_t),
          bool kWithFv>
inline void DescendRecordGroups(const DescentRecords& tree, const std::uint8_t* descriptors,
                                std::size_t n, std::uint32_t* words, std::uint32_t* fv_nodes,
                                int fv_depth) {
  constexpr std::size_t kGroup = 32;
  for (std::size_t base = 0; base < n; base += kGroup) {
    const std::size_t m = std::min(kGroup, n - base);
    std::uint32_t line_of[kGroup];
    std::uint32_t children_of[kGroup];
    std::uint32_t pending[kGroup];
    std::size_t num_pending = m;
    for (std::size_t i = 0; i < m; ++i) {
      line_of[i] = 0;
      children_of[i] = tree.root_children;
      pending[i] = static_cast<std::uint32_t>(i);
      if constexpr (kWithFv) fv_nodes[base + i] = 0;
    }
    for (int child_depth = 1; num_pending > 0; ++child_depth) {
      // The FeatureVector node is the child at fv_depth, or a leaf above it.
      const bool fv_here = kWithFv && child_depth == fv_depth;
      const bool fv_if_leaf = kWithFv && child_depth < fv_depth;
      std::size_t still_pending = 0;
      for (std::size_t p = 0; p < num_pending; ++p) {
        const std::uint32_t i = pending[p];
        const std::uint8_t* record = tree.records + std::size_t{line_of[i]} * 64;
        const std::uint32_t c = children_of[i];
        const std::uint32_t j = Nearest(descriptors + (base + i) * 32, record, c);
        const std::uint8_t* table = record + std::size_t{DescriptorLines(c)} * 64;
        std::uint32_t link;
        std::memcpy(&link, table + LinkOffset(j), 4);
        const bool leaf = (link & kLeafBit) != 0;
        if constexpr (kWithFv) {
          if (fv_here || (leaf && fv_if_leaf)) {
            std::uint32_t first_slot;
            std::memcpy(&first_slot, table, 4);
            fv_nodes[base + i] = tree.node_ids[first_slot + j];
          }
        }
        if (leaf) {
          words[base + i] = link & ~kLeafBit;
          // Transform reads the weight next; fetch it while the others descend.
          __builtin_prefetch(tree.weights + (link & ~kLeafBit));
          continue;
        }
        const std::uint32_t next_children = table[ChildrenOffset(c, j)];
        line_of[i] = link;
        children_of[i] = next_children;
        PrefetchRecord(tree.records + std::size_t{link} * 64, RecordLines(next_children));
        pending[still_pending++] = i;
      }
      num_pending = still_pending;
    }
  }
}

template <std::uint32_t (*Nearest)(const std::uint8_t*, const std::uint8_t*, std::uint32_t)>
inline void DescendRecords(const DescentRecords& tree, const std::uint8_t* descriptors,
                           std::size_t n, std::uint32_t* words, std::uint32_t* fv_nodes,
                           int fv_depth) {
  if (fv_nodes != nullptr) {
    DescendRecordGroups<Nearest, true>(tree, descriptors, n, words, fv_nodes, fv_depth);
  } else {
    DescendRecordGroups<Nearest, false>(tree, descriptors, n, words, nullptr, fv_depth);
  }
}

}  // namespace hbrb::kernels
