// Helpers shared by the tests: where the shared data lives, random trees and
// descriptors, temporary directories.
#pragma once

#include <gtest/gtest.h>

#include <cstdint>
#include <filesystem>
#include <functional>
#include <random>
#include <string>
#include <vector>

#include "hbrb/core/vocabulary.h"
#include "hbrb/util/error.h"

namespace hbrb::testing {

// The shared data folder: $HBRB_DATA_DIR, else the path configured at build time.
std::filesystem::path DataDir();

// Path of a file or folder under DataDir(), or an empty path when it is absent.
std::filesystem::path DataPath(const std::string& relative);

// The build tree (for tests that start a built executable).
std::filesystem::path BinaryDir();
// The source tree (deploy/ scripts the tests run).
std::filesystem::path SourceDir();

// Skips the current test, with a message naming what is missing, when a path
// under the shared data is absent. Use at the top of a test:
//   HBRB_REQUIRE_DATA(path, "interop/dbow2-k9L3/small_voc.yml.gz");
#define HBRB_REQUIRE_DATA(var, relative)                                                 \
  const std::filesystem::path var = ::hbrb::testing::DataPath(relative);                 \
  if (var.empty()) {                                                                     \
    GTEST_SKIP() << "shared data missing: " << (::hbrb::testing::DataDir() / (relative)) \
                 << " (set HBRB_DATA_DIR)";                                              \
  }

// Expects two specs to describe the same tree node by node (ids, parents,
// descriptors, leaves, words, weights), in the same order.
void ExpectSameSpec(const TreeSpec& a, const TreeSpec& b);

// Runs `f` and returns the code of the hbrb::Error it throws, its message in
// *message; records a test failure (and returns kInternal) when it throws none.
ErrorCode ErrorCodeOf(const std::function<void()>& f, std::string* message = nullptr);

// A fresh empty directory under the system temp dir, removed on destruction.
class TempDir {
 public:
  TempDir();
  ~TempDir();
  const std::filesystem::path& path() const { return path_; }

 private:
  std::filesystem::path path_;
};

// n random descriptors, packed.
std::vector<std::uint8_t> RandomDescriptors(std::size_t n, std::uint32_t seed);

// A random tree: every internal node has between min_children and k children,
// each leaf is at depth L unless `ragged` (then some stop early). Random
// descriptors; weights random in [0, 5) with roughly `dead_share` of the words
// at weight 0.
TreeSpec RandomTreeSpec(int k, int L, std::uint32_t seed, bool ragged = false, int min_children = 1,
                        double dead_share = 0.1, ScoringType scoring = ScoringType::kL1,
                        WeightingType weighting = WeightingType::kTfIdf);

// A full tree with exactly k children per internal node and all leaves at depth
// L, node ids in DBoW2 order (children of a node contiguous, depth first).
TreeSpec FullTreeSpec(int k, int L, std::uint32_t seed);

}  // namespace hbrb::testing
