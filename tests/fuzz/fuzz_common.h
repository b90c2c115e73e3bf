// Shared checks of the vocabulary fuzz targets: a reader either throws
// hbrb::Error or yields a tree that works and survives the writers.
#pragma once

#include <unistd.h>

#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <string>
#include <system_error>
#include <vector>

#include "hbrb/core/vocabulary.h"
#include "hbrb/io/io.h"
#include "hbrb/util/error.h"

namespace hbrb::fuzzing {

inline void Check(bool condition) {
  if (!condition) std::abort();
}

// A scratch directory made once per process (`tag` names it), on tmpfs where
// there is one: the durable targets fsync, which costs nothing there (on a
// disk it held them to a few runs a second). Removed at exit; left behind
// only by a crash.
inline const std::string& ScratchDirectory(const char* tag) {
  static const std::string dir = [tag] {
    std::string pattern = ::access("/dev/shm", W_OK) == 0 ? "/dev/shm" : "/tmp";
    pattern += std::string("/hbrb-fuzz-") + tag + "-XXXXXX";
    const char* made = ::mkdtemp(pattern.data());
    if (made == nullptr) std::abort();
    // A plain array: `dir` itself is destroyed before the handler runs.
    static char removed_at_exit[256];
    std::snprintf(removed_at_exit, sizeof(removed_at_exit), "%s", made);
    std::atexit([] {
      std::error_code ignored;
      std::filesystem::remove_all(removed_at_exit, ignored);
    });
    return std::string(made);
  }();
  return dir;
}

// Quantises a few descriptors and checks that writing the tree in every
// writable format, reading it back and writing it again gives the same bytes.
inline void Exercise(const Vocabulary& vocabulary) {
  std::vector<std::uint8_t> descriptors(8 * kDescriptorBytes);
  for (std::size_t i = 0; i < descriptors.size(); ++i) {
    descriptors[i] = static_cast<std::uint8_t>(i * 37 + 11);
  }
  BowVector bow;
  FeatureVector fv;
  vocabulary.Transform(descriptors.data(), 8, &bow, &fv, 1);
  for (const BowEntry& entry : bow) Check(entry.word < vocabulary.num_words());
  for (VocabularyFormat format : {VocabularyFormat::kNative, VocabularyFormat::kOrbSlamText,
                                  VocabularyFormat::kOrbSlamBinary}) {
    std::vector<std::uint8_t> first;
    try {
      first = SerializeVocabulary(vocabulary, format);
    } catch (const Error& e) {
      // A weight beyond a format's range is refused, not written wrongly.
      Check(e.code() == ErrorCode::kInvalidArgument);
      continue;
    }
    LoadedVocabulary again = ParseVocabulary(first.data(), first.size(), "rewritten");
    Check(again.format == format);
    Check(again.vocabulary->num_nodes() == vocabulary.num_nodes());
    Check(again.vocabulary->num_words() == vocabulary.num_words());
    Check(SerializeVocabulary(*again.vocabulary, format) == first);
  }
}

// Runs `read` (bytes -> TreeSpec) and the checks above on one input.
template <typename Reader>
int FuzzReader(const std::uint8_t* data, std::size_t size, Reader read) {
  VocabularyPtr vocabulary;
  try {
    TreeSpec spec = read(data, size);
    vocabulary = Vocabulary::FromSpec(spec, "fuzz");
  } catch (const Error&) {
    return 0;
  }
  Exercise(*vocabulary);
  return 0;
}

}  // namespace hbrb::fuzzing
