// Helpers shared by the vocabulary file readers and writers.
#pragma once

#include <cstddef>
#include <cstdint>
#include <cstring>
#include <string>
#include <string_view>
#include <vector>

#include "hbrb/core/vocabulary.h"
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
// Throws Error (kCorrupt) "<source>: offset N: <what>".
[[noreturn]] void ThrowCorruptAt(const std::string& source, std::size_t offset,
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

// Bounds-checked little-endian reads from an in-memory file.
class ByteReader {
 public:
  ByteReader(const std::uint8_t* data, std::size_t size, const std::string& source)
      : data_(data), size_(size), source_(source) {}

  std::size_t offset() const { return offset_; }
  std::size_t remaining() const { return size_ - offset_; }
  const std::string& source() const { return source_; }

  // Throws unless `n` more bytes are available; `what` names them.
  void Require(std::size_t n, const char* what) const {
    if (n > remaining()) {
      ThrowCorruptAt(source_, offset_,
                     std::string("file truncated in ") + what + " (needs " + std::to_string(n) +
                         " bytes, " + std::to_string(remaining()) + " left)");
    }
  }
  const std::uint8_t* Bytes(std::size_t n, const char* what) {
    Require(n, what);
    const std::uint8_t* p = data_ + offset_;
    offset_ += n;
    return p;
  }
  std::uint8_t U8(const char* what) { return *Bytes(1, what); }
  std::uint16_t U16(const char* what) {
    return static_cast<std::uint16_t>(LoadLittleEndian(Bytes(2, what), 2));
  }
  std::uint32_t U32(const char* what) {
    return static_cast<std::uint32_t>(LoadLittleEndian(Bytes(4, what), 4));
  }
  std::int32_t I32(const char* what) { return static_cast<std::int32_t>(U32(what)); }
  std::uint64_t U64(const char* what) { return LoadLittleEndian(Bytes(8, what), 8); }
  float F32(const char* what) {
    std::uint32_t bits = U32(what);
    float value;
    std::memcpy(&value, &bits, sizeof(value));
    return value;
  }
  double F64(const char* what) {
    std::uint64_t bits = U64(what);
    double value;
    std::memcpy(&value, &bits, sizeof(value));
    return value;
  }

  static std::uint64_t LoadLittleEndian(const std::uint8_t* p, int bytes) {
    std::uint64_t value = 0;
    for (int i = bytes - 1; i >= 0; --i) value = (value << 8) | p[i];
    return value;
  }

 private:
  const std::uint8_t* data_;
  std::size_t size_;
  std::size_t offset_ = 0;
  const std::string& source_;
};

// Little-endian appends for the binary writers.
inline void AppendU32(std::uint32_t value, std::vector<std::uint8_t>* out) {
  for (int i = 0; i < 4; ++i) out->push_back(static_cast<std::uint8_t>(value >> (8 * i)));
}
inline void AppendF32(float value, std::vector<std::uint8_t>* out) {
  std::uint32_t bits;
  std::memcpy(&bits, &value, sizeof(bits));
  AppendU32(bits, out);
}

}  // namespace hbrb::io_internal
