// libFuzzer target: ORB-SLAM text reader.
#include <string_view>

#include "fuzz_common.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  return hbrb::fuzzing::FuzzReader(data, size, [](const std::uint8_t* d, std::size_t n) {
    return hbrb::ReadOrbSlamText(std::string_view(reinterpret_cast<const char*>(d), n), "fuzz");
  });
}
