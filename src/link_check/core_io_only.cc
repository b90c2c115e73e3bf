// Built against hbrb::core and hbrb::io only (see src/CMakeLists.txt): loads a
// vocabulary file and transforms one descriptor, so the link needs the tree,
// the transform and every format reader, and nothing above them.
#include <cstdint>
#include <exception>
#include <iostream>
#include <vector>

#include "hbrb/core/vocabulary.h"
#include "hbrb/io/io.h"

int main(int argc, char** argv) {
  if (argc != 2) {
    std::cerr << "usage: hbrb_core_io_link_check VOCABULARY\n";
    return 2;
  }
  try {
    const hbrb::LoadedVocabulary loaded = hbrb::LoadVocabulary(argv[1]);
    const std::vector<std::uint8_t> descriptor(32, 0);
    hbrb::BowVector bow;
    loaded.vocabulary->Transform(descriptor.data(), 1, &bow);
    std::cout << hbrb::FormatName(loaded.format) << " words " << loaded.vocabulary->num_words()
              << " bow " << bow.size() << "\n";
  } catch (const std::exception& e) {
    std::cerr << e.what() << "\n";
    return 1;
  }
  return 0;
}
