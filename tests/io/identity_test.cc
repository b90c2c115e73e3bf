// The vocabulary identity (Vocabulary::checksum): kept by every write -> read
// cycle of every format, changed by anything that decides words, feature
// vectors or BoW values.
#include <cmath>
#include <string>
#include <vector>

#include "formats_test_util.h"
#include "hbrb/util/bytes.h"

namespace hbrb::testing {
namespace {

const VocabularyFormat kAll[] = {VocabularyFormat::kNative,        VocabularyFormat::kOrbSlamText,
                                 VocabularyFormat::kOrbSlamBinary, VocabularyFormat::kYaml,
                                 VocabularyFormat::kFbow,          VocabularyFormat::kDbow3};

VocabularyPtr ReadBack(const Vocabulary& vocabulary, VocabularyFormat format, bool gzip) {
  std::vector<std::uint8_t> bytes = SerializeVocabulary(vocabulary, format, gzip);
  LoadedVocabulary loaded = ParseVocabulary(bytes.data(), bytes.size(), "identity");
  EXPECT_EQ(loaded.format, format);
  EXPECT_EQ(loaded.gzipped, gzip);
  return loaded.vocabulary;
}

TEST(Identity, EveryWriteReadCycleKeepsIt) {
  // Full trees (FBoW holds them) with weights that no short decimal or
  // binary32 holds exactly, L1 / TF-IDF and other scorings.
  std::uint32_t seed = 100;
  for (ScoringType scoring : {ScoringType::kL1, ScoringType::kL2}) {
    for (int L : {1, 3, 5}) {
      TreeSpec spec = FullTreeSpec(4, L, ++seed);
      spec.scoring = scoring;
      for (NodeRecord& node : spec.nodes) {
        if (node.is_leaf) node.weight = std::log(1.0 + node.id / 7.0) / 3.0;
      }
      VocabularyPtr original = Build(spec);
      for (VocabularyFormat format : kAll) {
        for (bool gzip : {false, true}) {
          SCOPED_TRACE(std::string(FormatName(format)) + (gzip ? ".gz" : "") +
                       " L=" + std::to_string(L) + " " + ScoringName(scoring));
          if (format == VocabularyFormat::kFbow && scoring != ScoringType::kL1) {
            std::string message;
            EXPECT_EQ(ErrorCodeOf([&] { SerializeVocabulary(*original, format); }, &message),
                      ErrorCode::kInvalidArgument);
            EXPECT_NE(message.find("l2"), std::string::npos) << message;
            continue;
          }
          VocabularyPtr loaded = ReadBack(*original, format, gzip);
          EXPECT_EQ(loaded->checksum(), original->checksum());
          const bool f32 =
              format == VocabularyFormat::kOrbSlamBinary || format == VocabularyFormat::kFbow;
          ExpectSameTransforms(*original, *loaded, seed, f32 ? 1e-6 : 0);
          ExpectSameSpec(RoundWeightsFor(original->ToSpec(), format), loaded->ToSpec());
        }
      }
    }
  }
}

TEST(Identity, AChainThroughEveryFormatKeepsIt) {
  TreeSpec spec = FullTreeSpec(5, 3, 7);
  for (NodeRecord& node : spec.nodes) {
    if (node.is_leaf) node.weight = 1.0 / (1 + node.id % 13);
  }
  VocabularyPtr current = Build(spec);
  const std::uint32_t identity = current->checksum();
  for (VocabularyFormat format :
       {VocabularyFormat::kOrbSlamText, VocabularyFormat::kFbow, VocabularyFormat::kYaml,
        VocabularyFormat::kOrbSlamBinary, VocabularyFormat::kDbow3, VocabularyFormat::kNative,
        VocabularyFormat::kOrbSlamText}) {
    current = ReadBack(*current, format, false);
    EXPECT_EQ(current->checksum(), identity) << "after " << FormatName(format);
  }
}

// A copy of `spec` changed by `change`, and whether its identity differs.
bool IdentityChanges(const TreeSpec& spec, void (*change)(TreeSpec*)) {
  TreeSpec changed = spec;
  change(&changed);
  return Build(spec)->checksum() != Build(changed)->checksum();
}

NodeRecord* FirstLeaf(TreeSpec* spec) {
  for (NodeRecord& node : spec->nodes) {
    if (node.is_leaf) return &node;
  }
  return nullptr;
}

TEST(Identity, ChangesWithWhatDecidesWordsAndValues) {
  const TreeSpec spec = FullTreeSpec(3, 3, 9);
  // Identical trees agree.
  EXPECT_FALSE(IdentityChanges(spec, [](TreeSpec*) {}));
  // One descriptor bit.
  EXPECT_TRUE(IdentityChanges(spec, [](TreeSpec* s) { s->nodes[5].descriptor[31] ^= 1; }));
  // A weight by one binary32 step.
  EXPECT_TRUE(IdentityChanges(spec, [](TreeSpec* s) {
    NodeRecord* leaf = FirstLeaf(s);
    leaf->weight = std::nextafter(static_cast<float>(leaf->weight), 100.0f);
  }));
  // Scoring, weighting, L.
  EXPECT_TRUE(IdentityChanges(spec, [](TreeSpec* s) { s->scoring = ScoringType::kL2; }));
  EXPECT_TRUE(IdentityChanges(spec, [](TreeSpec* s) { s->weighting = WeightingType::kIdf; }));
  EXPECT_TRUE(IdentityChanges(spec, [](TreeSpec* s) { s->L = 4; }));
  // Two words swapped.
  EXPECT_TRUE(IdentityChanges(spec, [](TreeSpec* s) {
    NodeRecord* a = FirstLeaf(s);
    NodeRecord* b = a + 1;
    std::swap(a->word, b->word);
  }));
  // Sibling order (ties go to the first sibling).
  EXPECT_TRUE(IdentityChanges(spec, [](TreeSpec* s) { std::swap(s->nodes[0], s->nodes[1]); }));
  // k decides nothing once the tree is built, and a weight below binary32's
  // precision is the documented blind spot.
  EXPECT_FALSE(IdentityChanges(spec, [](TreeSpec* s) { s->k = 7; }));
  EXPECT_FALSE(IdentityChanges(spec, [](TreeSpec* s) {
    NodeRecord* leaf = FirstLeaf(s);
    leaf->weight = std::nextafter(leaf->weight, 100.0);
  }));
}

TEST(Identity, NegativeZeroWeightIsZero) {
  TreeSpec spec = FullTreeSpec(2, 2, 3);
  TreeSpec negative = spec;
  FirstLeaf(&spec)->weight = 0.0;
  FirstLeaf(&negative)->weight = -0.0;
  EXPECT_EQ(Build(spec)->checksum(), Build(negative)->checksum());
}

}  // namespace
}  // namespace hbrb::testing

namespace hbrb::testing {
namespace {

std::uint32_t BitwiseCrc32c(const std::uint8_t* data, std::size_t size, std::uint32_t crc) {
  crc = ~crc;
  for (std::size_t i = 0; i < size; ++i) {
    crc ^= data[i];
    for (int bit = 0; bit < 8; ++bit) crc = (crc >> 1) ^ (0x82F63B78u & (0u - (crc & 1u)));
  }
  return ~crc;
}

// The definition of docs/formats.md section 2.6, computed from the native
// file's bytes with a bitwise CRC-32C.
TEST(Identity, FollowsItsDefinition) {
  for (std::uint32_t seed : {1u, 2u, 3u}) {
    VocabularyPtr vocabulary =
        Build(RandomTreeSpec(6, 4, seed, true, 1, 0.2, ScoringType::kKL, WeightingType::kTf));
    std::vector<std::uint8_t> image = vocabulary->NativeImage();
    auto u32 = [&](std::size_t at) { return LoadLittleEndian<std::uint32_t>(image.data() + at); };
    auto u64 = [&](std::size_t at) { return LoadLittleEndian<std::uint64_t>(image.data() + at); };
    const std::uint32_t num_words = u32(40);
    const std::uint64_t blocks = u64(48), weights = u64(80);
    std::uint32_t crc = BitwiseCrc32c(image.data() + blocks, weights - blocks, 0);
    for (std::uint32_t w = 0; w < num_words; ++w) {
      const float rounded =
          static_cast<float>(LoadLittleEndian<double>(image.data() + weights + 8 * w));
      crc = BitwiseCrc32c(reinterpret_cast<const std::uint8_t*>(&rounded), 4, crc);
    }
    crc = BitwiseCrc32c(image.data() + 20, 12, crc);  // L, scoring, weighting.
    EXPECT_EQ(vocabulary->checksum(), crc) << "seed " << seed;
    // The file's own payload CRC is a different number: integrity, not identity.
    EXPECT_NE(vocabulary->checksum(), u32(96));
  }
}

}  // namespace
}  // namespace hbrb::testing
