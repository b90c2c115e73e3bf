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

// The kernel for a level (kBest resolved; a level the CPU lacks is lowered).
NearestFn NearestFor(SimdLevel level);

}  // namespace hbrb::kernels
