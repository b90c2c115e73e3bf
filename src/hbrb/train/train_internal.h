// Hot loops of the trainer, compiled once per SIMD level (scalar, AVX2,
// AVX-512) from one source, train_kernels.inc, and chosen at run time with
// KernelsFor, as core's query kernels are. Every level returns the same bits:
// every kernel computes each descriptor's result on its own, in a fixed order
// of float operations, so results depend neither on the level nor on how the
// descriptors are split between threads.
#pragma once

#include <cstddef>
#include <cstdint>

#include "hbrb/util/simd.h"

namespace hbrb::train_internal {

// Centroids handled per lane group by the real assignment.
inline constexpr int kLanes = 16;
// Floats in the nibble tables of one lane group: 64 nibble positions x 16
// nibble values x kLanes centroids.
inline constexpr std::size_t kTableFloatsPerGroup = 64 * 16 * kLanes;

// Floats in the byte tables of one lane group: 32 bytes x 256 values x kLanes.
inline constexpr std::size_t kByteTableFloatsPerGroup = 32 * 256 * kLanes;

// Lane groups needed for k centroids.
inline int LaneGroups(int k) { return (k + kLanes - 1) / kLanes; }

// The kernels of one SIMD level.
struct TrainKernels {
  // Builds the nibble tables for k real centroids (k x 256 floats): for a 0/1
  // vector x, ||x - c||^2 = ||c||^2 + sum over set bits i of (1 - 2 c_i).
  // Table entry [g][p][v][lane] is the sum of (1 - 2 c_i) over the dimensions
  // of nibble p whose bit is set in v, for centroid 16 g + lane; bias[16 g +
  // lane] is ||c||^2 (+infinity for padding lanes). `tables` holds
  // LaneGroups(k) * kTableFloatsPerGroup floats, `bias` LaneGroups(k) * 16;
  // both 64-byte aligned.
  void (*build_nibble_tables)(const float* centroids, int k, float* tables, float* bias);

  // The same with one table per descriptor byte (entry [g][b][v][lane]);
  // larger to build, half the lookups per descriptor.
  void (*build_byte_tables)(const float* centroids, int k, float* tables, float* bias);

  // For m packed descriptors: the index of the nearest real centroid (ties to
  // the lowest index) into labels, and, when best is not null, its squared
  // distance.
  void (*assign_real)(const std::uint8_t* descriptors, std::size_t m, const float* tables,
                      const float* bias, int k, std::uint8_t* labels, float* best);
  // assign_real with byte tables from build_byte_tables.
  void (*assign_real_bytes)(const std::uint8_t* descriptors, std::size_t m, const float* tables,
                            const float* bias, int k, std::uint8_t* labels, float* best);

  // assign_real_bytes (byte_tables) or assign_real for k <= 16 that skips the
  // members whose labels cannot change: upper[i] bounds the distance (not
  // squared) to the member's centre, lower[i] the distance to every other
  // centre; shifts[c] is how far centre c moved since the bounds were set. A
  // member is recomputed unless upper + shift < lower - shift by a margin far
  // above float rounding, so the labels equal those of the full computation.
  // Returns the members recomputed.
  std::size_t (*assign_real_bounded)(const std::uint8_t* descriptors, std::size_t m,
                                     bool byte_tables, const float* tables, const float* bias,
                                     int k, const float* shifts, std::uint8_t* labels, float* upper,
                                     float* lower);

  // For m packed descriptors: the index of the nearest of k packed binary
  // centres in Hamming distance (ties to the lowest index) and, when
  // distances is not null, that distance.
  void (*assign_hamming)(const std::uint8_t* descriptors, std::size_t m,
                         const std::uint8_t* centres, int k, std::uint8_t* labels,
                         std::uint32_t* distances);

  // Hamming distance of each of m packed descriptors to one packed point.
  void (*hamming_to_point)(const std::uint8_t* descriptors, std::size_t m,
                           const std::uint8_t* point, std::uint32_t* distances);

  // Adds, per label, the per-dimension bit counts of the m descriptors:
  // counts[label * 256 + dim] (dimension 8 b + j is bit 7 - j of byte b).
  void (*accumulate_bits)(const std::uint8_t* descriptors, std::size_t m,
                          const std::uint8_t* labels, int k, std::uint32_t* counts);

  // For the members whose label differs from `previous`, moves their bit
  // counts from the previous cluster to the new one. Returns how many changed.
  std::size_t (*update_bits_for_changed)(const std::uint8_t* descriptors, std::size_t m,
                                         const std::uint8_t* labels, const std::uint8_t* previous,
                                         int k, std::uint32_t* counts);
};

// The kernels of each level (train_kernels_<level>.cc). A level the CPU lacks
// must not be called: use KernelsFor.
const TrainKernels& ScalarTrainKernels();
const TrainKernels& Avx2TrainKernels();
const TrainKernels& Avx512TrainKernels();

// The kernels for a level: kBest resolved by ResolveSimdLevel (so HBRB_SIMD
// is honoured), a level the CPU lacks lowered to one it has.
const TrainKernels& KernelsFor(SimdLevel level);

}  // namespace hbrb::train_internal
