// The trainer's kernels, included once by each train_kernels_<level>.cc: each
// includer is compiled for one SIMD level (see CMakeLists.txt), and everything
// here has internal linkage, so every level gets its own copy of every kernel
// (and of every helper it inlines). The source is the same for all levels and
// the objects are built without FMA contraction, so every level performs the
// same float operations in the same order and returns the same bits.
//
// Only builtins and this file's own helpers are used, never an inline function
// of the standard library: such a function would be emitted by every level's
// object under one name, and the linker could hand the AVX-512 copy to the
// scalar code.
//
// Every kernel computes each descriptor's result on its own, in a fixed order
// of float operations, so results do not depend on how the descriptors are
// split between threads. The contracts are those of TrainKernels
// (train_internal.h).

#include <cstddef>
#include <cstdint>
#include <cstring>
#include <limits>

#include "hbrb/train/train_internal.h"

namespace hbrb::train_internal {
namespace {

constexpr float kInfinity = std::numeric_limits<float>::infinity();

// LaneGroups(k), with internal linkage.
inline int Groups(int k) { return (k + kLanes - 1) / kLanes; }

typedef float Lanes16 __attribute__((vector_size(64)));

// kExpand[v]: byte j (least significant first) is bit 7 - j of v, so that
// adding expansions counts the dimensions 8 b + j of a byte in parallel.
struct ExpandTable {
  std::uint64_t values[256];
  constexpr std::uint64_t operator[](int v) const { return values[v]; }
};
constexpr ExpandTable MakeExpandTable() {
  ExpandTable table{};
  for (int v = 0; v < 256; ++v) {
    std::uint64_t e = 0;
    for (int j = 0; j < 8; ++j) {
      if ((v >> (7 - j)) & 1) e |= std::uint64_t{1} << (8 * j);
    }
    table.values[v] = e;
  }
  return table;
}
constexpr ExpandTable kExpand = MakeExpandTable();

inline std::uint64_t Load64(const std::uint8_t* p) {
  std::uint64_t v;
  std::memcpy(&v, p, 8);
  return v;
}

// Fills `table` (`chunks` runs of 2^bits entries of kLanes floats) so that entry
// v of chunk p holds, per lane, the sum of the lane's weights over the set bits
// of v, bit (bits - 1 - j) of v standing for dimension bits * p + j (MSB first).
// Each entry extends an entry with one bit fewer, so building is one add each.
template <int kBits>
void BuildSubsetSums(const float (&weights)[256][kLanes], float* table) {
  constexpr int kEntries = 1 << kBits;
  constexpr int kChunks = 256 / kBits;
  for (int p = 0; p < kChunks; ++p) {
    float* entries = table + p * kEntries * kLanes;
    for (int lane = 0; lane < kLanes; ++lane) entries[lane] = 0.f;
    for (int v = 1; v < kEntries; ++v) {
      const int low = __builtin_ctz(v);
      const int dim = kBits * p + (kBits - 1 - low);
      const float* previous = entries + (v & (v - 1)) * kLanes;
      float* entry = entries + v * kLanes;
      for (int lane = 0; lane < kLanes; ++lane) entry[lane] = previous[lane] + weights[dim][lane];
    }
  }
}

// For each group of kLanes centroids: bias = ||c||^2 (infinity for lanes past
// k) and per-dimension weights 1 - 2 c_i, tabulated by BuildSubsetSums.
template <int kBits>
void BuildTables(const float* centroids, int k, float* tables, float* bias,
                 std::size_t floats_per_group) {
  const int groups = Groups(k);
  for (int g = 0; g < groups; ++g) {
    float* group_bias = bias + g * kLanes;
    float weights[256][kLanes];
    for (int lane = 0; lane < kLanes; ++lane) {
      const int c = g * kLanes + lane;
      if (c >= k) {
        group_bias[lane] = kInfinity;
        for (int i = 0; i < 256; ++i) weights[i][lane] = 0.f;
        continue;
      }
      const float* centroid = centroids + static_cast<std::size_t>(c) * 256;
      float norm = 0.f;
      for (int i = 0; i < 256; ++i) {
        norm += centroid[i] * centroid[i];
        weights[i][lane] = 1.f - 2.f * centroid[i];
      }
      group_bias[lane] = norm;
    }
    BuildSubsetSums<kBits>(weights, tables + g * floats_per_group);
  }
}

void BuildNibbleTables(const float* centroids, int k, float* tables, float* bias) {
  BuildTables<4>(centroids, k, tables, bias, kTableFloatsPerGroup);
}

// Index of the smallest of the first `lanes` values; ties to the lowest.
inline int ArgMin(const float* values, int lanes, float* best) {
  int label = 0;
  float value = values[0];
  for (int lane = 1; lane < lanes; ++lane) {
    const bool smaller = values[lane] < value;
    value = smaller ? values[lane] : value;
    label = smaller ? lane : label;
  }
  *best = value;
  return label;
}

// Folds the kLanes distances of centroid group g (sums without the bias) into
// the running best over all groups; ties keep the earlier centroid.
__attribute__((always_inline)) inline void FoldGroup(const Lanes16& sums, const float* bias, int g,
                                                     int k, float* best_distance, int* best_label) {
  Lanes16 group_bias;
  std::memcpy(&group_bias, bias + g * kLanes, sizeof(group_bias));
  const Lanes16 distance = sums + group_bias;
  float values[kLanes];
  std::memcpy(values, &distance, sizeof(values));
  const int lanes = k - g * kLanes < kLanes ? k - g * kLanes : kLanes;
  float group_best;
  const int label = ArgMin(values, lanes, &group_best);
  if (group_best < *best_distance) {
    *best_distance = group_best;
    *best_label = g * kLanes + label;
  }
}

void BuildByteTables(const float* centroids, int k, float* tables, float* bias) {
  BuildTables<8>(centroids, k, tables, bias, kByteTableFloatsPerGroup);
}

void AssignReal(const std::uint8_t* descriptors, std::size_t m, const float* tables,
                const float* bias, int k, std::uint8_t* labels, float* best) {
  const int groups = Groups(k);
  for (std::size_t i = 0; i < m; ++i) {
    const std::uint8_t* x = descriptors + i * 32;
    float best_distance = kInfinity;
    int best_label = 0;
    for (int g = 0; g < groups; ++g) {
      const Lanes16* table = reinterpret_cast<const Lanes16*>(tables + g * kTableFloatsPerGroup);
      Lanes16 a0 = {}, a1 = {}, a2 = {}, a3 = {};
#pragma GCC unroll 16
      for (int b = 0; b < 32; b += 2) {
        a0 += table[(2 * b) * 16 + (x[b] >> 4)];
        a1 += table[(2 * b + 1) * 16 + (x[b] & 15)];
        a2 += table[(2 * b + 2) * 16 + (x[b + 1] >> 4)];
        a3 += table[(2 * b + 3) * 16 + (x[b + 1] & 15)];
      }
      FoldGroup(((a0 + a1) + (a2 + a3)), bias, g, k, &best_distance, &best_label);
    }
    labels[i] = static_cast<std::uint8_t>(best_label);
    if (best != nullptr) best[i] = best_distance;
  }
}

void AssignRealBytes(const std::uint8_t* descriptors, std::size_t m, const float* tables,
                     const float* bias, int k, std::uint8_t* labels, float* best) {
  const int groups = Groups(k);
  std::size_t i = 0;
  if (groups == 1) {
    const Lanes16* table = reinterpret_cast<const Lanes16*>(tables);
    Lanes16 group_bias;
    std::memcpy(&group_bias, bias, sizeof(group_bias));
    for (; i + 2 <= m; i += 2) {
      const std::uint8_t* x = descriptors + i * 32;
      const std::uint8_t* y = x + 32;
      Lanes16 a0 = {}, a1 = {}, b0 = {}, b1 = {};
#pragma GCC unroll 16
      for (int b = 0; b < 32; b += 2) {
        a0 += table[b * 256 + x[b]];
        b0 += table[b * 256 + y[b]];
        a1 += table[(b + 1) * 256 + x[b + 1]];
        b1 += table[(b + 1) * 256 + y[b + 1]];
      }
      const Lanes16 dx = (a0 + a1) + group_bias;
      const Lanes16 dy = (b0 + b1) + group_bias;
      float vx[kLanes], vy[kLanes];
      std::memcpy(vx, &dx, sizeof(vx));
      std::memcpy(vy, &dy, sizeof(vy));
      float bx, by;
      labels[i] = static_cast<std::uint8_t>(ArgMin(vx, k, &bx));
      labels[i + 1] = static_cast<std::uint8_t>(ArgMin(vy, k, &by));
      if (best != nullptr) {
        best[i] = bx;
        best[i + 1] = by;
      }
    }
  }
  for (; i < m; ++i) {
    const std::uint8_t* x = descriptors + i * 32;
    float best_distance = kInfinity;
    int best_label = 0;
    for (int g = 0; g < groups; ++g) {
      const Lanes16* table =
          reinterpret_cast<const Lanes16*>(tables + g * kByteTableFloatsPerGroup);
      Lanes16 a0 = {}, a1 = {};
#pragma GCC unroll 16
      for (int b = 0; b < 32; b += 2) {
        a0 += table[b * 256 + x[b]];
        a1 += table[(b + 1) * 256 + x[b + 1]];
      }
      FoldGroup((a0 + a1), bias, g, k, &best_distance, &best_label);
    }
    labels[i] = static_cast<std::uint8_t>(best_label);
    if (best != nullptr) best[i] = best_distance;
  }
}

std::size_t AssignRealBounded(const std::uint8_t* descriptors, std::size_t m, bool byte_tables,
                              const float* tables, const float* bias, int k, const float* shifts,
                              std::uint8_t* labels, float* upper, float* lower) {
  // Largest and second largest centre shift, for the lower bounds.
  int top = 0;
  for (int c = 1; c < k; ++c) {
    if (shifts[c] > shifts[top]) top = c;
  }
  float top_shift = shifts[top], next_shift = 0.f;
  for (int c = 0; c < k; ++c) {
    if (c != top && shifts[c] > next_shift) next_shift = shifts[c];
  }
  constexpr float kMargin = 1e-3f;
  const Lanes16* table = reinterpret_cast<const Lanes16*>(tables);
  Lanes16 group_bias;
  std::memcpy(&group_bias, bias, sizeof(group_bias));
  // Pass 1: update the bounds, list the members that need their distances.
  constexpr std::size_t kBatch = 512;
  std::uint32_t pending[kBatch + 1];
  std::size_t computed = 0;
  for (std::size_t start = 0; start < m; start += kBatch) {
    const std::size_t end = start + kBatch < m ? start + kBatch : m;
    std::size_t count = 0;
    for (std::size_t i = start; i < end; ++i) {
      const int own = labels[i];
      const float u = upper[i] + shifts[own];
      const float l = lower[i] - (own == top ? next_shift : top_shift);
      upper[i] = u;
      lower[i] = l;
      pending[count] = static_cast<std::uint32_t>(i);
      count += !(u + kMargin < l);
    }
    computed += count;
    // Pass 2: full distances of the listed members.
    for (std::size_t p = 0; p < count; ++p) {
      const std::size_t i = pending[p];
      const std::uint8_t* x = descriptors + i * 32;
      Lanes16 distance;
      if (byte_tables) {
        Lanes16 a0 = {}, a1 = {};
#pragma GCC unroll 16
        for (int b = 0; b < 32; b += 2) {
          a0 += table[b * 256 + x[b]];
          a1 += table[(b + 1) * 256 + x[b + 1]];
        }
        distance = (a0 + a1) + group_bias;
      } else {
        Lanes16 a0 = {}, a1 = {}, a2 = {}, a3 = {};
#pragma GCC unroll 16
        for (int b = 0; b < 32; b += 2) {
          a0 += table[(2 * b) * 16 + (x[b] >> 4)];
          a1 += table[(2 * b + 1) * 16 + (x[b] & 15)];
          a2 += table[(2 * b + 2) * 16 + (x[b + 1] >> 4)];
          a3 += table[(2 * b + 3) * 16 + (x[b + 1] & 15)];
        }
        distance = ((a0 + a1) + (a2 + a3)) + group_bias;
      }
      float values[kLanes];
      std::memcpy(values, &distance, sizeof(values));
      int label = 0;
      float best = values[0], second = kInfinity;
      for (int lane = 1; lane < k; ++lane) {
        const float v = values[lane];
        const bool below_best = v < best;
        const bool below_second = v < second;
        second = below_best ? best : (below_second ? v : second);
        best = below_best ? v : best;
        label = below_best ? lane : label;
      }
      labels[i] = static_cast<std::uint8_t>(label);
      upper[i] = __builtin_sqrtf(best > 0.f ? best : 0.f);
      lower[i] = __builtin_sqrtf(second > 0.f ? second : 0.f);
    }
  }
  return computed;
}

void AssignHamming(const std::uint8_t* descriptors, std::size_t m, const std::uint8_t* centres,
                   int k, std::uint8_t* labels, std::uint32_t* distances) {
  for (std::size_t i = 0; i < m; ++i) {
    const std::uint8_t* x = descriptors + i * 32;
    const std::uint64_t x0 = Load64(x), x1 = Load64(x + 8), x2 = Load64(x + 16),
                        x3 = Load64(x + 24);
    std::uint32_t best_distance = 1000;
    int best_label = 0;
    for (int c = 0; c < k; ++c) {
      const std::uint8_t* y = centres + c * 32;
      const std::uint32_t d = static_cast<std::uint32_t>(
          __builtin_popcountll(x0 ^ Load64(y)) + __builtin_popcountll(x1 ^ Load64(y + 8)) +
          __builtin_popcountll(x2 ^ Load64(y + 16)) + __builtin_popcountll(x3 ^ Load64(y + 24)));
      if (d < best_distance) {
        best_distance = d;
        best_label = c;
      }
    }
    labels[i] = static_cast<std::uint8_t>(best_label);
    if (distances != nullptr) distances[i] = best_distance;
  }
}

void HammingToPoint(const std::uint8_t* descriptors, std::size_t m, const std::uint8_t* point,
                    std::uint32_t* distances) {
  const std::uint64_t y0 = Load64(point), y1 = Load64(point + 8), y2 = Load64(point + 16),
                      y3 = Load64(point + 24);
  for (std::size_t i = 0; i < m; ++i) {
    const std::uint8_t* x = descriptors + i * 32;
    distances[i] = static_cast<std::uint32_t>(
        __builtin_popcountll(Load64(x) ^ y0) + __builtin_popcountll(Load64(x + 8) ^ y1) +
        __builtin_popcountll(Load64(x + 16) ^ y2) + __builtin_popcountll(Load64(x + 24) ^ y3));
  }
}

void AccumulateBits(const std::uint8_t* descriptors, std::size_t m, const std::uint8_t* labels,
                    int k, std::uint32_t* counts) {
  // Byte-wide counters, flushed before any of them can reach 256.
  constexpr std::size_t kBlock = 255;
  std::uint64_t packed[256][32];
  std::uint32_t in_block[256];
  for (std::size_t start = 0; start < m; start += kBlock) {
    const std::size_t end = start + kBlock < m ? start + kBlock : m;
    for (int c = 0; c < k; ++c) in_block[c] = 0;
    for (std::size_t i = start; i < end; ++i) {
      const int c = labels[i];
      if (in_block[c]++ == 0) std::memset(packed[c], 0, sizeof(packed[c]));
      const std::uint8_t* x = descriptors + i * 32;
      std::uint64_t* row = packed[c];
      for (int b = 0; b < 32; ++b) row[b] += kExpand[x[b]];
    }
    for (int c = 0; c < k; ++c) {
      if (in_block[c] == 0) continue;
      std::uint32_t* out = counts + static_cast<std::size_t>(c) * 256;
      for (int b = 0; b < 32; ++b) {
        const std::uint64_t v = packed[c][b];
        for (int j = 0; j < 8; ++j)
          out[8 * b + j] += static_cast<std::uint32_t>((v >> (8 * j)) & 0xFF);
      }
    }
  }
}

std::size_t UpdateBitsForChanged(const std::uint8_t* descriptors, std::size_t m,
                                 const std::uint8_t* labels, const std::uint8_t* previous, int k,
                                 std::uint32_t* counts) {
  constexpr std::size_t kBlock = 255;
  std::uint64_t added[256][32];
  std::uint64_t removed[256][32];
  std::uint32_t touched_add[256], touched_remove[256];
  std::size_t changed = 0;
  std::size_t i = 0;
  while (i < m) {
    for (int c = 0; c < k; ++c) touched_add[c] = touched_remove[c] = 0;
    std::size_t in_block = 0;
    for (; i < m && in_block < kBlock; ++i) {
      const int to = labels[i], from = previous[i];
      if (to == from) continue;
      ++in_block;
      if (touched_add[to]++ == 0) std::memset(added[to], 0, sizeof(added[to]));
      if (touched_remove[from]++ == 0) std::memset(removed[from], 0, sizeof(removed[from]));
      const std::uint8_t* x = descriptors + i * 32;
      for (int b = 0; b < 32; ++b) {
        const std::uint64_t e = kExpand[x[b]];
        added[to][b] += e;
        removed[from][b] += e;
      }
    }
    changed += in_block;
    for (int c = 0; c < k; ++c) {
      std::uint32_t* out = counts + static_cast<std::size_t>(c) * 256;
      if (touched_add[c] != 0) {
        for (int b = 0; b < 32; ++b) {
          const std::uint64_t v = added[c][b];
          for (int j = 0; j < 8; ++j)
            out[8 * b + j] += static_cast<std::uint32_t>((v >> (8 * j)) & 0xFF);
        }
      }
      if (touched_remove[c] != 0) {
        for (int b = 0; b < 32; ++b) {
          const std::uint64_t v = removed[c][b];
          for (int j = 0; j < 8; ++j)
            out[8 * b + j] -= static_cast<std::uint32_t>((v >> (8 * j)) & 0xFF);
        }
      }
    }
  }
  return changed;
}

// This level's kernels.
constexpr TrainKernels kLevelKernels = {
    .build_nibble_tables = BuildNibbleTables,
    .build_byte_tables = BuildByteTables,
    .assign_real = AssignReal,
    .assign_real_bytes = AssignRealBytes,
    .assign_real_bounded = AssignRealBounded,
    .assign_hamming = AssignHamming,
    .hamming_to_point = HammingToPoint,
    .accumulate_bits = AccumulateBits,
    .update_bits_for_changed = UpdateBitsForChanged,
};

}  // namespace
}  // namespace hbrb::train_internal
