#include "hbrb/util/crc32c.h"

#include <array>
#include <cstring>

namespace hbrb {
namespace {

constexpr std::uint32_t kCastagnoli = 0x82F63B78u;  // Reflected polynomial.

std::array<std::uint32_t, 256> MakeCrcTable() {
  std::array<std::uint32_t, 256> table{};
  for (std::uint32_t i = 0; i < 256; ++i) {
    std::uint32_t crc = i;
    for (int bit = 0; bit < 8; ++bit) crc = (crc >> 1) ^ (kCastagnoli & (0u - (crc & 1u)));
    table[i] = crc;
  }
  return table;
}

__attribute__((target("sse4.2"))) std::uint32_t Crc32cHardware(const void* data, std::size_t size,
                                                               std::uint32_t crc) {
  const auto* p = static_cast<const std::uint8_t*>(data);
  std::uint64_t state = ~crc;
  while (size >= 8) {
    std::uint64_t word;
    std::memcpy(&word, p, 8);
    state = __builtin_ia32_crc32di(state, word);
    p += 8;
    size -= 8;
  }
  auto state32 = static_cast<std::uint32_t>(state);
  while (size > 0) {
    state32 = __builtin_ia32_crc32qi(state32, *p++);
    --size;
  }
  return ~state32;
}

}  // namespace

std::uint32_t Crc32cScalar(const void* data, std::size_t size, std::uint32_t crc) {
  static const std::array<std::uint32_t, 256> table = MakeCrcTable();
  const auto* p = static_cast<const std::uint8_t*>(data);
  crc = ~crc;
  for (std::size_t i = 0; i < size; ++i) crc = (crc >> 8) ^ table[(crc ^ p[i]) & 0xFFu];
  return ~crc;
}

std::uint32_t Crc32c(const void* data, std::size_t size, std::uint32_t crc, SimdLevel level) {
  // Every CPU with AVX2 has SSE 4.2's crc32 instruction; the scalar level is
  // the table-driven reference.
  return ResolveSimdLevel(level) == SimdLevel::kScalar ? Crc32cScalar(data, size, crc)
                                                       : Crc32cHardware(data, size, crc);
}

}  // namespace hbrb
