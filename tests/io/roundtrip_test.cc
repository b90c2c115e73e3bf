// Every writable format read back gives the same tree.
#include <algorithm>
#include <map>
#include <numeric>
#include <random>
#include <string>
#include <vector>

#include "formats_test_util.h"
#include "hbrb/util/bytes.h"

namespace hbrb::testing {
namespace {

const VocabularyFormat kWritable[] = {
    VocabularyFormat::kNative, VocabularyFormat::kOrbSlamText, VocabularyFormat::kOrbSlamBinary,
    VocabularyFormat::kYaml,   VocabularyFormat::kFbow,        VocabularyFormat::kDbow3};

struct TreeCase {
  int k;
  int L;
  bool ragged;
  int min_children;
  ScoringType scoring;
  WeightingType weighting;
};

const TreeCase kTrees[] = {
    {10, 3, false, 10, ScoringType::kL1, WeightingType::kTfIdf},
    {5, 4, true, 1, ScoringType::kL2, WeightingType::kTf},
    {3, 6, true, 2, ScoringType::kChiSquare, WeightingType::kIdf},
    {8, 2, true, 1, ScoringType::kBhattacharyya, WeightingType::kBinary},
    {2, 10, false, 1, ScoringType::kDotProduct, WeightingType::kTfIdf},
    {20, 2, false, 15, ScoringType::kKL, WeightingType::kTfIdf},
};

TEST(RoundTrip, EveryWritableFormatKeepsTheTree) {
  std::uint32_t seed = 11;
  for (const TreeCase& tree : kTrees) {
    for (VocabularyFormat format : kWritable) {
      SCOPED_TRACE(std::string(FormatName(format)) + " k=" + std::to_string(tree.k) +
                   " L=" + std::to_string(tree.L));
      TreeSpec spec =
          RoundWeightsFor(RandomTreeSpec(tree.k, tree.L, ++seed, tree.ragged, tree.min_children,
                                         0.1, tree.scoring, tree.weighting),
                          format);
      VocabularyPtr original = Build(spec);
      if (format == VocabularyFormat::kFbow && !FbowCanHold(spec)) {
        EXPECT_EQ(ErrorCodeOf([&] { SerializeVocabulary(*original, format); }),
                  ErrorCode::kInvalidArgument);
        continue;
      }
      std::vector<std::uint8_t> bytes = SerializeVocabulary(*original, format);
      LoadedVocabulary loaded = ParseVocabulary(bytes.data(), bytes.size(), "roundtrip");
      EXPECT_EQ(loaded.format, format);
      ExpectSameSpec(original->ToSpec(), loaded.vocabulary->ToSpec());
      EXPECT_EQ(original->checksum(), loaded.vocabulary->checksum());
      ExpectSameTransforms(*original, *loaded.vocabulary, seed);
      // Written again, the file is byte-identical.
      EXPECT_EQ(SerializeVocabulary(*loaded.vocabulary, format), bytes);
    }
  }
}

TEST(RoundTrip, TextWeightsRoundTripExactly) {
  TreeSpec spec = RandomTreeSpec(6, 3, 5, true);
  // Weights no short decimal holds, and extremes of the double range.
  std::size_t leaf = 0;
  for (NodeRecord& node : spec.nodes) {
    if (!node.is_leaf) continue;
    const double special[] = {1.0 / 3.0, 4.9406564584124654e-324, 2.2250738585072014e-308,
                              1e30,      123456.789012345678,     0.1};
    if (leaf < std::size(special)) node.weight = special[leaf];
    ++leaf;
  }
  VocabularyPtr original = Build(spec);
  std::vector<std::uint8_t> bytes = SerializeVocabulary(*original, VocabularyFormat::kOrbSlamText);
  VocabularyPtr loaded = ParseVocabulary(bytes.data(), bytes.size(), "text").vocabulary;
  ASSERT_EQ(loaded->num_words(), original->num_words());
  for (WordId w = 0; w < original->num_words(); ++w) {
    EXPECT_EQ(loaded->word_weight(w), original->word_weight(w)) << "word " << w;
  }
  EXPECT_EQ(loaded->checksum(), original->checksum());
  ExpectSameTransforms(*original, *loaded, 3);
  // DBoW2's own 6-digit weights are written as they were.
  std::string line = "0 1";
  for (int i = 0; i < 32; ++i) line += " 7";
  const std::string file = "2 1  0 0\n" + line + " 0.693147\n" + line + " 1e-05\n";
  VocabularyPtr six =
      ParseVocabulary(reinterpret_cast<const std::uint8_t*>(file.data()), file.size(), "six.txt")
          .vocabulary;
  EXPECT_EQ(AsStringView(SerializeVocabulary(*six, VocabularyFormat::kOrbSlamText)), file);
}

TEST(RoundTrip, TextToBinaryToNativeToTextKeepsEveryNode) {
  // Weights binary32 holds, so that no step rounds.
  TreeSpec spec = RoundWeightsFor(RandomTreeSpec(7, 4, 21, true, 1), VocabularyFormat::kFbow);
  VocabularyPtr start = Build(spec);
  std::vector<std::uint8_t> text = SerializeVocabulary(*start, VocabularyFormat::kOrbSlamText);
  VocabularyPtr from_text = ParseVocabulary(text.data(), text.size(), "a.txt").vocabulary;
  std::vector<std::uint8_t> bin = SerializeVocabulary(*from_text, VocabularyFormat::kOrbSlamBinary);
  VocabularyPtr from_bin = ParseVocabulary(bin.data(), bin.size(), "a.bin").vocabulary;
  std::vector<std::uint8_t> native = SerializeVocabulary(*from_bin, VocabularyFormat::kNative);
  VocabularyPtr from_native = ParseVocabulary(native.data(), native.size(), "a.hbrb").vocabulary;
  std::vector<std::uint8_t> text_again =
      SerializeVocabulary(*from_native, VocabularyFormat::kOrbSlamText);
  EXPECT_EQ(text, text_again);
  // Node ids, parents, descriptors and word ids survive every step.
  TreeSpec a = from_text->ToSpec();
  TreeSpec b = from_native->ToSpec();
  ASSERT_EQ(a.nodes.size(), spec.nodes.size());
  ASSERT_EQ(b.nodes.size(), spec.nodes.size());
  for (std::size_t i = 0; i < spec.nodes.size(); ++i) {
    for (const TreeSpec* other : {&a, &b}) {
      const NodeRecord& x = spec.nodes[i];
      const NodeRecord& y = other->nodes[i];
      ASSERT_EQ(x.id, y.id);
      ASSERT_EQ(x.parent, y.parent);
      ASSERT_EQ(x.descriptor, y.descriptor);
      ASSERT_EQ(x.is_leaf, y.is_leaf);
      if (x.is_leaf) {
        ASSERT_EQ(x.word, y.word);
      }
    }
  }
  ExpectSameTransforms(*from_text, *from_native, 8, 1e-6);
}

// Ids that the ORB-SLAM formats cannot hold are renumbered; quantisation is
// the same up to that renumbering.
TEST(RoundTrip, OrbSlamWritersRenumberForeignIds) {
  TreeSpec spec = RandomTreeSpec(5, 4, 33, true, 2);
  // Permute node ids and word ids, keeping the tree and the sibling order.
  std::mt19937 rng(4);
  std::vector<NodeId> new_id(spec.nodes.size() + 1);
  std::iota(new_id.begin(), new_id.end(), 0);
  std::shuffle(new_id.begin() + 1, new_id.end(), rng);
  std::size_t words = 0;
  for (const NodeRecord& node : spec.nodes) words += node.is_leaf;
  std::vector<WordId> new_word(words);
  std::iota(new_word.begin(), new_word.end(), 0);
  std::shuffle(new_word.begin(), new_word.end(), rng);
  for (NodeRecord& node : spec.nodes) {
    node.id = new_id[node.id];
    node.parent = new_id[node.parent];
    if (node.is_leaf) node.word = new_word[node.word];
  }
  VocabularyPtr original = Build(spec);
  ASSERT_FALSE(IsOrbSlamOrdered(original->ToSpec()));
  // Word of the original -> descriptor of its leaf, to match up renumbered words.
  std::map<WordId, Descriptor> leaf_of;
  for (const NodeRecord& node : spec.nodes) {
    if (node.is_leaf) leaf_of[node.word] = node.descriptor;
  }
  for (VocabularyFormat format :
       {VocabularyFormat::kOrbSlamText, VocabularyFormat::kOrbSlamBinary}) {
    SCOPED_TRACE(FormatName(format));
    std::vector<std::uint8_t> bytes = SerializeVocabulary(*original, format);
    VocabularyPtr loaded = ParseVocabulary(bytes.data(), bytes.size(), "renumbered").vocabulary;
    TreeSpec renumbered = loaded->ToSpec();
    EXPECT_TRUE(IsOrbSlamOrdered(renumbered));
    ASSERT_EQ(renumbered.nodes.size(), spec.nodes.size());
    std::map<WordId, Descriptor> new_leaf_of;
    for (const NodeRecord& node : renumbered.nodes) {
      if (node.is_leaf) new_leaf_of[node.word] = node.descriptor;
    }
    std::vector<std::uint8_t> descriptors = RandomDescriptors(2000, 99);
    std::vector<WordId> before(2000), after(2000);
    original->Quantize(descriptors.data(), 2000, before.data());
    loaded->Quantize(descriptors.data(), 2000, after.data());
    std::map<WordId, WordId> mapping;
    for (std::size_t i = 0; i < before.size(); ++i) {
      ASSERT_EQ(leaf_of[before[i]], new_leaf_of[after[i]]);
      auto [it, inserted] = mapping.emplace(before[i], after[i]);
      ASSERT_EQ(it->second, after[i]) << "word " << before[i] << " maps to two words";
    }
    // The new file is in DBoW2 order and keeps its ids from now on.
    EXPECT_EQ(SerializeVocabulary(*loaded, format), bytes);
  }
}

TEST(RoundTrip, SaveAndLoadFilesByExtension) {
  TempDir dir;
  const char* names[] = {"v.txt",  "v.bin",   "v.hbrb",   "V.TXT",    "v.yml",    "v.yaml",
                         "v.fbow", "v.dbow3", "v.yml.gz", "w.txt.gz", "v.FBOW.GZ"};
  for (const char* name : names) {
    std::string path = (dir.path() / name).string();
    VocabularyFormat format = FormatFromExtension(path);
    VocabularyPtr original = Build(FullTreeSpec(4, 3, 77));
    SaveVocabulary(*original, path, format);
    LoadedVocabulary loaded = LoadVocabulary(path);
    EXPECT_EQ(loaded.format, format) << name;
    EXPECT_EQ(loaded.gzipped, IsGzipPath(path)) << name;
    EXPECT_EQ(loaded.vocabulary->checksum(), original->checksum()) << name;
    EXPECT_EQ(ReadFileBytes(path), SerializeVocabulary(*original, format, IsGzipPath(path)))
        << name;
  }
  EXPECT_EQ(FormatFromExtension("a.txt"), VocabularyFormat::kOrbSlamText);
  EXPECT_EQ(FormatFromExtension("a.bin"), VocabularyFormat::kOrbSlamBinary);
  EXPECT_EQ(FormatFromExtension("a.hbrb"), VocabularyFormat::kNative);
  EXPECT_EQ(FormatFromExtension("a.yml.gz"), VocabularyFormat::kYaml);
  EXPECT_EQ(FormatFromExtension("a.Yaml"), VocabularyFormat::kYaml);
  EXPECT_EQ(FormatFromExtension("a.fbow"), VocabularyFormat::kFbow);
  EXPECT_EQ(FormatFromExtension("a.dbow3"), VocabularyFormat::kDbow3);
  for (const char* bad : {"a.yml.zip", "a.gz", "a", "a.json", "served.ym"}) {
    std::string message;
    EXPECT_EQ(ErrorCodeOf([&] { FormatFromExtension(bad); }, &message), ErrorCode::kInvalidArgument)
        << bad;
    EXPECT_NE(message.find(".dbow3 dbow3"), std::string::npos) << message;
    EXPECT_NE(message.find(bad), std::string::npos) << message;
  }
  // Only the written file is left: no temporary.
  std::size_t files = 0;
  for (const auto& entry : std::filesystem::directory_iterator(dir.path())) {
    (void)entry;
    ++files;
  }
  EXPECT_EQ(files, std::size(names));
  try {
    LoadVocabulary((dir.path() / "missing.txt").string());
    ADD_FAILURE() << "no error for a missing file";
  } catch (const Error& e) {
    EXPECT_EQ(e.code(), ErrorCode::kNotFound);
    EXPECT_NE(std::string(e.what()).find("missing.txt"), std::string::npos);
  }
  VocabularyPtr original = Build(RandomTreeSpec(4, 3, 77, true));
  EXPECT_THROW(SaveVocabulary(*original, (dir.path() / "no/such/dir/v.txt").string(),
                              VocabularyFormat::kOrbSlamText),
               Error);
}

TEST(RoundTrip, FormatNames) {
  for (VocabularyFormat format : kWritable) {
    EXPECT_EQ(ParseWritableFormat(FormatName(format)), format);
  }
  std::string message;
  EXPECT_EQ(ErrorCodeOf([] { ParseWritableFormat("yml"); }, &message), ErrorCode::kInvalidArgument);
  EXPECT_NE(message.find("dbow3"), std::string::npos) << message;
}

}  // namespace
}  // namespace hbrb::testing
