// Hot loops of the trainer. Every kernel computes each descriptor's result on
// its own, in a fixed order of float operations, so results do not depend on
// how the descriptors are split between threads.
#pragma once

#include <cstddef>
#include <cstdint>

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

// Builds the nibble tables for k real centroids (k x 256 floats): for a 0/1
// vector x, ||x - c||^2 = ||c||^2 + sum over set bits i of (1 - 2 c_i). Table
// entry [g][p][v][lane] is the sum of (1 - 2 c_i) over the dimensions of
// nibble p whose bit is set in v, for centroid 16 g + lane; bias[16 g + lane]
// is ||c||^2 (+infinity for padding lanes). `tables` holds
// LaneGroups(k) * kTableFloatsPerGroup floats, `bias` LaneGroups(k) * 16; both
// 64-byte aligned.
void BuildNibbleTables(const float* centroids, int k, float* tables, float* bias);

// The same with one table per descriptor byte (entry [g][b][v][lane]); larger
// to build, half the lookups per descriptor.
void BuildByteTables(const float* centroids, int k, float* tables, float* bias);

// For m packed descriptors: the index of the nearest real centroid (ties to
// the lowest index) into labels, and, when best is not null, its squared
// distance.
void AssignReal(const std::uint8_t* descriptors, std::size_t m, const float* tables,
                const float* bias, int k, std::uint8_t* labels, float* best);
// AssignReal with byte tables from BuildByteTables.
void AssignRealBytes(const std::uint8_t* descriptors, std::size_t m, const float* tables,
                     const float* bias, int k, std::uint8_t* labels, float* best);

// AssignRealBytes (byte_tables) or AssignReal for k <= 16 that skips the members whose labels
// cannot change: upper[i] bounds the distance (not squared) to the member's centre, lower[i] the
// distance to every other centre; shifts[c] is how far centre c moved since the bounds were set. A
// member is recomputed unless upper + shift < lower - shift by a margin far above float rounding,
// so the labels equal those of the full computation. Returns the members recomputed.
std::size_t AssignRealBounded(const std::uint8_t* descriptors, std::size_t m, bool byte_tables,
                              const float* tables, const float* bias, int k, const float* shifts,
                              std::uint8_t* labels, float* upper, float* lower);

// For m packed descriptors: the index of the nearest of k packed binary
// centres in Hamming distance (ties to the lowest index) and that distance.
void AssignHamming(const std::uint8_t* descriptors, std::size_t m, const std::uint8_t* centres,
                   int k, std::uint8_t* labels, std::uint32_t* distances);

// Hamming distance of each of m packed descriptors to one packed point.
void HammingToPoint(const std::uint8_t* descriptors, std::size_t m, const std::uint8_t* point,
                    std::uint32_t* distances);

// Adds, per label, the per-dimension bit counts of the m descriptors:
// counts[label * 256 + dim] (dimension 8 b + j is bit 7 - j of byte b).
void AccumulateBits(const std::uint8_t* descriptors, std::size_t m, const std::uint8_t* labels,
                    int k, std::uint32_t* counts);

// For the members whose label differs from `previous`, moves their bit counts
// from the previous cluster to the new one. Returns how many changed.
std::size_t UpdateBitsForChanged(const std::uint8_t* descriptors, std::size_t m,
                                 const std::uint8_t* labels, const std::uint8_t* previous, int k,
                                 std::uint32_t* counts);

}  // namespace hbrb::train_internal
