// One set of limits (hbrb/util/limits.h): every reader and writer applies it,
// and a writer refuses what its reader, or ORB-SLAM's, would refuse.
#include "hbrb/util/limits.h"

#include <gtest/gtest.h>

#include <string>

#include "hbrb/core/vocabulary.h"
#include "hbrb/io/io.h"
#include "test_support.h"

namespace hbrb {
namespace {

// A one-level tree of k leaves with distinct descriptors.
VocabularyPtr Flat(int k) {
  TreeSpec spec;
  spec.k = k;
  spec.L = 1;
  for (int i = 0; i < k; ++i) {
    NodeRecord node;
    node.id = static_cast<NodeId>(i + 1);
    node.parent = 0;
    node.descriptor[0] = static_cast<std::uint8_t>(i);
    node.descriptor[1] = static_cast<std::uint8_t>(i >> 8);
    node.weight = 1.0 + i;
    node.is_leaf = true;
    node.word = static_cast<WordId>(i);
    spec.nodes.push_back(node);
  }
  return Vocabulary::FromSpec(spec, "flat");
}

TEST(Limits, OrbSlamWritersRefuseWhatOrbSlamsLoaderRefuses) {
  const VocabularyPtr wide = Flat(kOrbSlamMaxBranching + 12);
  for (VocabularyFormat format :
       {VocabularyFormat::kOrbSlamText, VocabularyFormat::kOrbSlamBinary}) {
    std::string message;
    EXPECT_EQ(testing::ErrorCodeOf([&] { SerializeVocabulary(*wide, format); }, &message),
              ErrorCode::kInvalidArgument)
        << FormatName(format);
    EXPECT_NE(message.find("ORB-SLAM"), std::string::npos) << message;
    EXPECT_NE(message.find("k = 32"), std::string::npos) << message;
    EXPECT_NE(message.find(std::to_string(kOrbSlamMaxBranching)), std::string::npos) << message;
  }
  // The native format holds it, and reads it back.
  const std::vector<std::uint8_t> native = SerializeVocabulary(*wide, VocabularyFormat::kNative);
  const LoadedVocabulary back = ParseVocabulary(native.data(), native.size(), "wide.hbrb");
  EXPECT_EQ(back.vocabulary->k(), kOrbSlamMaxBranching + 12);
  // At the limit, ORB-SLAM's formats write and read back.
  const VocabularyPtr at_limit = Flat(kOrbSlamMaxBranching);
  for (VocabularyFormat format :
       {VocabularyFormat::kOrbSlamText, VocabularyFormat::kOrbSlamBinary}) {
    const std::vector<std::uint8_t> bytes = SerializeVocabulary(*at_limit, format);
    EXPECT_EQ(ParseVocabulary(bytes.data(), bytes.size(), "limit").vocabulary->num_words(),
              static_cast<std::size_t>(kOrbSlamMaxBranching));
  }
}

TEST(Limits, TreesBeyondTheLimitsAreRefusedOnLoad) {
  std::string message;
  EXPECT_EQ(testing::ErrorCodeOf([&] { Flat(kMaxBranching + 1); }, &message), ErrorCode::kCorrupt);
  EXPECT_NE(message.find(std::to_string(kMaxBranching)), std::string::npos) << message;
  TreeSpec deep;
  deep.k = 1;
  deep.L = kMaxDepth + 1;
  EXPECT_EQ(testing::ErrorCodeOf([&] { Vocabulary::FromSpec(deep, "deep"); }, &message),
            ErrorCode::kCorrupt);
  EXPECT_NE(message.find("L = 11"), std::string::npos) << message;
  // An ORB-SLAM text header beyond ORB-SLAM's k limit is refused on read, as
  // ORB-SLAM refuses it.
  const std::string text = "21 1  0 0\n";
  EXPECT_EQ(testing::ErrorCodeOf([&] { ReadOrbSlamText(text, "wide.txt"); }, &message),
            ErrorCode::kCorrupt);
  EXPECT_NE(message.find("k is 21"), std::string::npos) << message;
}

}  // namespace
}  // namespace hbrb
