// Whole-file reads and atomic, durable whole-file writes.
#pragma once

#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

#include "hbrb/util/aligned_buffer.h"

namespace hbrb {

// Reads a whole regular file into a 64-byte aligned buffer. Throws Error
// (kNotFound / kIo) naming the file.
AlignedBuffer ReadFileAligned(const std::string& path);
// Reads a whole file; throws Error (kNotFound / kIo) naming it.
std::vector<std::uint8_t> ReadFileBytes(const std::string& path);
// Writes bytes to path atomically and durably (temporary file
// "<path>.tmp.<pid>.<n>", fsync, rename, fsync of the directory). Throws Error
// naming the file: kResourceExhausted when the disk is full, kIo otherwise.
void WriteFileAtomically(const std::string& path, const void* data, std::size_t size);

}  // namespace hbrb
