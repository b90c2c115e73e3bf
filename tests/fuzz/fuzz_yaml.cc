// libFuzzer target: DBoW2/DBoW3 YAML (plain or gzipped) reader.
#include "fuzz_common.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  return hbrb::fuzzing::FuzzReader(data, size, [](const std::uint8_t* d, std::size_t n) {
    return hbrb::ReadYaml(d, n, "fuzz");
  });
}
