// The vocabulary alone from the installed package (hbrb::io on hbrb::core):
// no gRPC, no protobuf, no OpenCV in the link. C++20, as the core headers are.
//
// Usage: hbrb_core_consumer VOCABULARY
#include <cstdio>
#include <exception>

#include "hbrb/core/vocabulary.h"
#include "hbrb/io/io.h"

int main(int argc, char** argv) {
  if (argc != 2) {
    std::fprintf(stderr, "usage: hbrb_core_consumer VOCABULARY\n");
    return 2;
  }
  try {
    const hbrb::LoadedVocabulary loaded = hbrb::LoadVocabulary(argv[1]);
    std::vector<std::uint8_t> descriptors(32 * 10, 0x5a);
    hbrb::BowVector bow;
    loaded.vocabulary->Transform(descriptors.data(), 10, &bow);
    std::printf("hbrb core consumer: %zu words, a bag of %zu words\n",
                loaded.vocabulary->num_words(), bow.size());
    return bow.empty() ? 1 : 0;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "hbrb_core_consumer: %s\n", e.what());
    return 1;
  }
}
