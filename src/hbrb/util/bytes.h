// The one byte codec: bounds-checked little-endian reads from memory and
// little-endian appends to a buffer. Every binary format of the project (the
// vocabulary files, place snapshots, log records, frame geometry, descriptor
// files, BMP ground truth) is read and written through these two classes.
#pragma once

#include <bit>
#include <cstddef>
#include <cstdint>
#include <cstring>
#include <string>
#include <string_view>
#include <type_traits>
#include <vector>

namespace hbrb {

static_assert(std::endian::native == std::endian::little,
              "the byte codec copies little-endian values as they are in memory");

// Throws Error (kCorrupt) "<source>: offset N: <what>".
[[noreturn]] void ThrowCorruptAt(const std::string& source, std::size_t offset,
                                 const std::string& what);

// A little-endian value stored at `p` (no bounds check: for fields already
// range-checked as a block).
template <typename T>
T LoadLittleEndian(const std::uint8_t* p) {
  static_assert(std::is_trivially_copyable_v<T>);
  T value;
  std::memcpy(&value, p, sizeof(T));
  return value;
}

// The bytes of a buffer as a string_view.
inline std::string_view AsStringView(const std::vector<std::uint8_t>& bytes) {
  return std::string_view(reinterpret_cast<const char*>(bytes.data()), bytes.size());
}

// Reads little-endian fields from [data, data + size). Every read names what
// it reads; a read past the end throws Error (kCorrupt) naming the source, the
// offset and the field, so a truncated file is never read out of bounds.
class ByteReader {
 public:
  ByteReader(const std::uint8_t* data, std::size_t size, std::string source)
      : data_(data), size_(size), source_(std::move(source)) {}
  ByteReader(std::string_view bytes, std::string source)
      : ByteReader(reinterpret_cast<const std::uint8_t*>(bytes.data()), bytes.size(),
                   std::move(source)) {}

  std::size_t offset() const { return offset_; }
  std::size_t size() const { return size_; }
  std::size_t remaining() const { return size_ - offset_; }
  const std::string& source() const { return source_; }

  // Throws unless `n` more bytes are available; `what` names them.
  void Require(std::size_t n, const char* what) const {
    if (n > remaining()) {
      Fail(std::string("truncated in ") + what + " (needs " + std::to_string(n) + " bytes, " +
           std::to_string(remaining()) + " left)");
    }
  }
  // The next `n` bytes, consumed.
  const std::uint8_t* Bytes(std::size_t n, const char* what) {
    Require(n, what);
    const std::uint8_t* p = data_ + offset_;
    offset_ += n;
    return p;
  }
  void Skip(std::size_t n, const char* what) { Bytes(n, what); }
  // A trivially copyable value of its size, as stored (little-endian).
  template <typename T>
  T Get(const char* what) {
    static_assert(std::is_trivially_copyable_v<T>);
    T value;
    std::memcpy(&value, Bytes(sizeof(T), what), sizeof(T));
    return value;
  }
  std::uint8_t U8(const char* what) { return Get<std::uint8_t>(what); }
  std::uint16_t U16(const char* what) { return Get<std::uint16_t>(what); }
  std::uint32_t U32(const char* what) { return Get<std::uint32_t>(what); }
  std::int32_t I32(const char* what) { return Get<std::int32_t>(what); }
  std::uint64_t U64(const char* what) { return Get<std::uint64_t>(what); }
  float F32(const char* what) { return Get<float>(what); }
  double F64(const char* what) { return Get<double>(what); }
  // A u32 length, then that many bytes.
  std::string SizedString(const char* what) {
    const std::uint32_t length = U32(what);
    const std::uint8_t* p = Bytes(length, what);
    return std::string(reinterpret_cast<const char*>(p), length);
  }

  // Throws Error (kCorrupt) naming the source and the current offset.
  [[noreturn]] void Fail(const std::string& what) const { ThrowCorruptAt(source_, offset_, what); }

 private:
  const std::uint8_t* data_;
  std::size_t size_;
  std::size_t offset_ = 0;
  std::string source_;
};

// Appends little-endian fields to a byte buffer it owns.
class ByteWriter {
 public:
  ByteWriter() = default;
  explicit ByteWriter(std::size_t reserve) { out_.reserve(reserve); }

  template <typename T>
  void Put(T value) {
    static_assert(std::is_trivially_copyable_v<T>);
    const auto* bytes = reinterpret_cast<const std::uint8_t*>(&value);
    out_.insert(out_.end(), bytes, bytes + sizeof(T));
  }
  void U8(std::uint8_t value) { Put(value); }
  void U16(std::uint16_t value) { Put(value); }
  void U32(std::uint32_t value) { Put(value); }
  void I32(std::int32_t value) { Put(value); }
  void U64(std::uint64_t value) { Put(value); }
  void F32(float value) { Put(value); }
  void F64(double value) { Put(value); }
  void Bytes(const void* data, std::size_t size) {
    const auto* bytes = static_cast<const std::uint8_t*>(data);
    out_.insert(out_.end(), bytes, bytes + size);
  }
  // A u32 length, then the bytes (the reader's SizedString).
  void SizedString(std::string_view bytes) {
    U32(static_cast<std::uint32_t>(bytes.size()));
    Bytes(bytes.data(), bytes.size());
  }
  // Overwrites a u32 written earlier at `offset`.
  void PatchU32(std::size_t offset, std::uint32_t value) {
    std::memcpy(out_.data() + offset, &value, sizeof(value));
  }

  std::size_t size() const { return out_.size(); }
  const std::vector<std::uint8_t>& bytes() const { return out_; }
  std::vector<std::uint8_t> Take() { return std::move(out_); }
  // Empties the buffer, keeping its capacity (a writer reused per record).
  void Clear() { out_.clear(); }

 private:
  std::vector<std::uint8_t> out_;
};

}  // namespace hbrb
