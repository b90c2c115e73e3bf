// CRC-32C (Castagnoli), the one checksum of the project's own formats: native
// vocabularies, log records, descriptor files and place snapshots.
#pragma once

#include <cstddef>
#include <cstdint>

#include "hbrb/util/simd.h"

namespace hbrb {

// CRC-32C of a byte range, continuing from `crc` (0 to start). The scalar
// level is a table-driven reference; above it the SSE 4.2 crc32 instruction
// is used. HBRB_SIMD=scalar pins the reference (see simd.h).
std::uint32_t Crc32c(const void* data, std::size_t size, std::uint32_t crc = 0,
                     SimdLevel level = SimdLevel::kBest);
// The reference, always.
std::uint32_t Crc32cScalar(const void* data, std::size_t size, std::uint32_t crc = 0);

}  // namespace hbrb
