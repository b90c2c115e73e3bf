#include "test_support.h"

#include <unistd.h>

#include <cstdlib>
#include <functional>

namespace hbrb::testing {

std::filesystem::path DataDir() {
  if (const char* env = std::getenv("HBRB_DATA_DIR"); env != nullptr && *env != '\0') return env;
  return HBRB_DEFAULT_DATA_DIR;
}

std::filesystem::path DataPath(const std::string& relative) {
  std::filesystem::path path = DataDir() / relative;
  std::error_code ec;
  return std::filesystem::exists(path, ec) ? path : std::filesystem::path();
}

std::filesystem::path BinaryDir() { return HBRB_BINARY_DIR; }

std::filesystem::path SourceDir() { return HBRB_SOURCE_DIR; }

void ExpectSameSpec(const TreeSpec& a, const TreeSpec& b) {
  EXPECT_EQ(a.k, b.k);
  EXPECT_EQ(a.L, b.L);
  EXPECT_EQ(a.scoring, b.scoring);
  EXPECT_EQ(a.weighting, b.weighting);
  ASSERT_EQ(a.nodes.size(), b.nodes.size());
  for (std::size_t i = 0; i < a.nodes.size(); ++i) {
    const NodeRecord& x = a.nodes[i];
    const NodeRecord& y = b.nodes[i];
    ASSERT_EQ(x.id, y.id) << "node index " << i;
    ASSERT_EQ(x.parent, y.parent) << "node " << x.id;
    ASSERT_EQ(x.descriptor, y.descriptor) << "node " << x.id;
    ASSERT_EQ(x.is_leaf, y.is_leaf) << "node " << x.id;
    if (x.is_leaf) {
      ASSERT_EQ(x.word, y.word) << "node " << x.id;
      ASSERT_EQ(x.weight, y.weight) << "node " << x.id;
    }
  }
}

ErrorCode ErrorCodeOf(const std::function<void()>& f, std::string* message) {
  try {
    f();
  } catch (const Error& e) {
    if (message != nullptr) *message = e.what();
    return e.code();
  }
  ADD_FAILURE() << "no error thrown";
  return ErrorCode::kInternal;
}

TempDir::TempDir() {
  std::string pattern = (std::filesystem::temp_directory_path() / "hbrb-test-XXXXXX").string();
  if (mkdtemp(pattern.data()) == nullptr) throw std::runtime_error("mkdtemp failed");
  path_ = pattern;
}

TempDir::~TempDir() {
  std::error_code ec;
  std::filesystem::remove_all(path_, ec);
}

std::vector<std::uint8_t> RandomDescriptors(std::size_t n, std::uint32_t seed) {
  std::mt19937 rng(seed);
  std::vector<std::uint8_t> out(n * kDescriptorBytes);
  for (auto& byte : out) byte = static_cast<std::uint8_t>(rng());
  return out;
}

namespace {

Descriptor RandomDescriptor(std::mt19937& rng) {
  Descriptor d;
  for (auto& byte : d) byte = static_cast<std::uint8_t>(rng());
  return d;
}

}  // namespace

TreeSpec RandomTreeSpec(int k, int L, std::uint32_t seed, bool ragged, int min_children,
                        double dead_share, ScoringType scoring, WeightingType weighting) {
  std::mt19937 rng(seed);
  TreeSpec spec;
  spec.k = k;
  spec.L = L;
  spec.scoring = scoring;
  spec.weighting = weighting;
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  // Depth-first creation with the children of a node contiguous, as DBoW2.
  std::function<void(NodeId, int)> grow = [&](NodeId parent, int depth) {
    const int num_children = min_children + static_cast<int>(rng() % (k - min_children + 1));
    const std::size_t first = spec.nodes.size();
    for (int c = 0; c < num_children; ++c) {
      NodeRecord node;
      node.id = static_cast<NodeId>(spec.nodes.size() + 1);
      node.parent = parent;
      node.descriptor = RandomDescriptor(rng);
      const bool stop = depth + 1 == L || (ragged && unit(rng) < 0.25);
      node.is_leaf = stop;
      node.weight = stop && unit(rng) >= dead_share ? unit(rng) * 5.0 : 0.0;
      spec.nodes.push_back(node);
    }
    for (int c = 0; c < num_children; ++c) {
      const NodeRecord node = spec.nodes[first + c];
      if (!node.is_leaf) grow(node.id, depth + 1);
    }
  };
  grow(0, 0);
  AssignWordIdsInFileOrder(&spec);
  return spec;
}

TreeSpec FullTreeSpec(int k, int L, std::uint32_t seed) {
  return RandomTreeSpec(k, L, seed, /*ragged=*/false, /*min_children=*/k, /*dead_share=*/0.0);
}

}  // namespace hbrb::testing
