// libFuzzer target: DBoW3 binary reader.
#include "fuzz_common.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  return hbrb::fuzzing::FuzzReader(data, size, [](const std::uint8_t* d, std::size_t n) {
    return hbrb::ReadDbow3(d, n, "fuzz");
  });
}
