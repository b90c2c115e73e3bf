// Internal hot-loop kernels, one implementation per SIMD level.
#pragma once

#include <cstddef>
#include <cstdint>

#include "hbrb/util/simd.h"

namespace hbrb::kernels {

// Index in [0, count) of the packed 32-byte descriptor in `children` nearest to
// `query` in Hamming distance; ties go to the lowest index. count >= 1.
using NearestFn = std::uint32_t (*)(const std::uint8_t* query, const std::uint8_t* children,
                                    std::uint32_t count);

std::uint32_t NearestScalar(const std::uint8_t* query, const std::uint8_t* children,
                            std::uint32_t count);
std::uint32_t NearestAvx2(const std::uint8_t* query, const std::uint8_t* children,
                          std::uint32_t count);
std::uint32_t NearestAvx512(const std::uint8_t* query, const std::uint8_t* children,
                            std::uint32_t count);

// The kernels before NearestAvx512 and NearestAvx2 packed the distances of up
// to 16 children: the baseline's kernels. Two children per 512-bit register,
// and one child at a time; both for any count.
std::uint32_t NearestAvx512ByPairs(const std::uint8_t* query, const std::uint8_t* children,
                                   std::uint32_t count);
std::uint32_t NearestAvx2ByChild(const std::uint8_t* query, const std::uint8_t* children,
                                 std::uint32_t count);

// A tree's descent records (descent_records.h) as a descent reads them.
struct DescentRecords {
  const std::uint8_t* records = nullptr;    // The root's record at line 0.
  std::uint32_t root_children = 0;          // The root's number of children.
  const std::uint32_t* node_ids = nullptr;  // Node id by slot.
  const double* weights = nullptr;          // Weight by word id (prefetched for the transform).
};

// Quantises n packed descriptors over the records: words[i] the word of
// descriptor i and, when fv_nodes is not null, fv_nodes[i] its node at depth
// fv_depth (0: the root; the leaf where the leaf is shallower). One
// implementation (DescendRecords) with each level's NearestFn inlined.
using DescendFn = void (*)(const DescentRecords& tree, const std::uint8_t* descriptors,
                           std::size_t n, std::uint32_t* words, std::uint32_t* fv_nodes,
                           int fv_depth);

void DescendScalar(const DescentRecords& tree, const std::uint8_t* descriptors, std::size_t n,
                   std::uint32_t* words, std::uint32_t* fv_nodes, int fv_depth);
void DescendAvx2(const DescentRecords& tree, const std::uint8_t* descriptors, std::size_t n,
                 std::uint32_t* words, std::uint32_t* fv_nodes, int fv_depth);
void DescendAvx512(const DescentRecords& tree, const std::uint8_t* descriptors, std::size_t n,
                   std::uint32_t* words, std::uint32_t* fv_nodes, int fv_depth);

// One level's kernels.
struct KernelSet {
  NearestFn nearest = nullptr;           // Nearest child.
  DescendFn descend = nullptr;           // The records descent, `nearest` inlined.
  NearestFn baseline_nearest = nullptr;  // Descent::kSections's kernel.
};

// The one dispatch: the kernels of a level (kBest resolved; a level the CPU
// lacks is lowered).
KernelSet KernelsFor(SimdLevel level);

}  // namespace hbrb::kernels
