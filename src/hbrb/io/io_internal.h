// Helpers shared by the vocabulary file readers and writers.
#pragma once

#include <cstddef>
#include <cstdint>
#include <cstring>
#include <string>
#include <string_view>
#include <vector>

#include "hbrb/core/vocabulary.h"
#include "hbrb/util/bytes.h"
#include "hbrb/util/error.h"

namespace hbrb::io_internal {

// Header ranges accepted by the ORB-SLAM loader, applied to every format.
inline constexpr int kMaxK = 20;
inline constexpr int kMaxL = 10;
inline constexpr int kMaxScoring = 5;
inline constexpr int kMaxWeighting = 3;

// Throws Error (kCorrupt) "<source>: <where>: <what>".
[[noreturn]] void ThrowCorrupt(const std::string& source, const std::string& where,
                               const std::string& what);
// Checks k, L, scoring and weighting against the ranges above and stores them
// in `spec`; `where` names the place of the header in errors.
void SetHeader(long long k, long long L, long long scoring, long long weighting,
               const std::string& source, const std::string& where, TreeSpec* spec);

// True when `data` starts with the gzip magic.
bool IsGzip(const std::uint8_t* data, std::size_t size);
// Inflates a whole gzip stream (concatenated members included).
std::vector<std::uint8_t> Gunzip(const std::uint8_t* data, std::size_t size,
                                 const std::string& source);

using hbrb::ByteReader;
using hbrb::ThrowCorruptAt;

}  // namespace hbrb::io_internal
