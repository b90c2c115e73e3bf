#include <array>
#include <bit>
#include <cstring>

#include "hbrb/core/kernels.h"

namespace hbrb::kernels {

std::uint32_t NearestScalar(const std::uint8_t* query, const std::uint8_t* children,
                            std::uint32_t count) {
  std::uint64_t q[4];
  std::memcpy(q, query, 32);
  std::uint32_t best = 0;
  int best_distance = 257;
  for (std::uint32_t i = 0; i < count; ++i) {
    std::uint64_t c[4];
    std::memcpy(c, children + 32 * static_cast<std::size_t>(i), 32);
    int distance = std::popcount(q[0] ^ c[0]) + std::popcount(q[1] ^ c[1]) +
                   std::popcount(q[2] ^ c[2]) + std::popcount(q[3] ^ c[3]);
    if (distance < best_distance) {
      best_distance = distance;
      best = i;
    }
  }
  return best;
}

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

std::uint32_t Crc32c(const void* data, std::size_t size, std::uint32_t crc) {
  static const bool hardware = __builtin_cpu_supports("sse4.2");
  return hardware ? Crc32cHardware(data, size, crc) : Crc32cScalar(data, size, crc);
}

NearestFn NearestFor(SimdLevel level) {
  switch (ResolveSimdLevel(level)) {
    case SimdLevel::kAvx512:
      return NearestAvx512;
    case SimdLevel::kAvx2:
      return NearestAvx2;
    default:
      return NearestScalar;
  }
}

}  // namespace hbrb::kernels
