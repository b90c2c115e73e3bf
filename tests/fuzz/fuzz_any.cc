// libFuzzer target: format detection and every reader, the native one included.
#include "fuzz_common.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  hbrb::VocabularyPtr vocabulary;
  try {
    vocabulary = hbrb::ParseVocabulary(data, size, "fuzz").vocabulary;
  } catch (const hbrb::Error&) {
    return 0;
  }
  hbrb::fuzzing::Exercise(*vocabulary);
  return 0;
}
