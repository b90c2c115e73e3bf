// hbrb::dbow2::Vocabulary: local and remote transforms give the same DBoW2
// maps (and the library's own vectors), score() is the library's score, and a
// remote vocabulary pinned to one tree refuses answers of another.
#include "hbrb/client/dbow2_compat.h"

#include <gtest/gtest.h>

#include <opencv2/core.hpp>

#include "client_test_server.h"
#include "hbrb/client/keyframe_database_client.h"
#include "hbrb/core/scoring.h"
#include "hbrb/io/io.h"
#include "hbrb/keyframes/keyframe_database.h"

namespace hbrb {
namespace {

using client::Connection;
using client::VocabularyChangedError;

std::vector<cv::Mat> Rows(const std::vector<std::uint8_t>& packed) {
  cv::Mat all(static_cast<int>(packed.size() / 32), 32, CV_8U,
              const_cast<std::uint8_t*>(packed.data()));
  std::vector<cv::Mat> rows;
  for (int i = 0; i < all.rows; ++i) rows.push_back(all.row(i));
  return rows;
}

void ExpectSameAsLibrary(const Vocabulary& library, const std::vector<std::uint8_t>& packed,
                         const dbow2::BowVector& bow, const dbow2::FeatureVector& features,
                         int levelsup) {
  BowVector expected_bow;
  FeatureVector expected_features;
  library.Transform(packed.data(), packed.size() / 32, &expected_bow, &expected_features, levelsup);
  ASSERT_EQ(bow.size(), expected_bow.size());
  auto it = bow.begin();
  for (const BowEntry& e : expected_bow) {
    EXPECT_EQ(it->first, e.word);
    EXPECT_EQ(it->second, e.value);  // Bit-identical.
    ++it;
  }
  ASSERT_EQ(features.size(), expected_features.size());
  auto node = features.begin();
  for (const FeatureNode& n : expected_features) {
    EXPECT_EQ(node->first, n.node);
    EXPECT_EQ(node->second, std::vector<unsigned int>(n.features.begin(), n.features.end()));
    ++node;
  }
}

class Dbow2CompatTest : public ::testing::TestWithParam<bool> {};

// Random tree (false) or the real DBoW3 vocabulary of the interop data (true).
TEST_P(Dbow2CompatTest, LocalAndRemoteGiveIdenticalMaps) {
  testing::TempDir dir;
  std::string path;
  if (GetParam()) {
    HBRB_REQUIRE_DATA(real, "interop/dbow3-k10L5/vocabulary.yml.gz");
    path = real.string();
  } else {
    path = (dir.path() / "random.hbrb").string();
    SaveVocabulary(*testing::RandomTestVocabulary(3, 9, 4), path, VocabularyFormat::kNative);
  }
  const VocabularyPtr library = LoadVocabulary(path).vocabulary;
  testing::ClientTestServer server(library);
  const Connection connection = Connection::Open(server.Options());
  const dbow2::Vocabulary remote = dbow2::Vocabulary::Remote(connection);
  dbow2::Vocabulary local;
  ASSERT_TRUE(local.loadFromTextFile(path)) << local.last_error();
  EXPECT_TRUE(remote.remote());
  EXPECT_FALSE(local.remote());
  EXPECT_EQ(local.size(), library->num_words());
  EXPECT_EQ(remote.size(), library->num_words());
  EXPECT_EQ(remote.checksum(), library->checksum());
  EXPECT_EQ(remote.getBranchingFactor(), library->k());
  EXPECT_EQ(remote.getDepthLevels(), library->L());
  EXPECT_EQ(static_cast<int>(remote.getScoringType()), static_cast<int>(library->scoring()));
  EXPECT_EQ(static_cast<int>(local.getWeightingType()), static_cast<int>(library->weighting()));

  for (int levelsup : {0, 1, 2, 4}) {
    const std::vector<std::uint8_t> packed = testing::RandomDescriptors(500, 40 + levelsup);
    dbow2::BowVector local_bow, remote_bow, plain_bow;
    dbow2::FeatureVector local_features, remote_features;
    local.transform(Rows(packed), local_bow, local_features, levelsup);
    remote.transform(Rows(packed), remote_bow, remote_features, levelsup);
    remote.transform(packed.data(), packed.size() / 32, plain_bow);
    EXPECT_EQ(local_bow, remote_bow);
    EXPECT_EQ(local_features, remote_features);
    EXPECT_EQ(plain_bow, remote_bow);
    ExpectSameAsLibrary(*library, packed, remote_bow, remote_features, levelsup);
  }
  // score() is the library's score of the same vectors.
  const std::vector<std::uint8_t> a = testing::RandomDescriptors(300, 1);
  const std::vector<std::uint8_t> b = testing::RandomDescriptors(300, 2);
  dbow2::BowVector va, vb;
  local.transform(Rows(a), va);
  remote.transform(Rows(b), vb);
  BowVector la, lb;
  library->Transform(a.data(), 300, &la);
  library->Transform(b.data(), 300, &lb);
  EXPECT_EQ(remote.score(va, vb), Score(la, lb, library->scoring()));
  EXPECT_EQ(local.score(va, vb), Score(la, lb, library->scoring()));
}

INSTANTIATE_TEST_SUITE_P(Vocabularies, Dbow2CompatTest, ::testing::Bool());

TEST(Dbow2CompatErrorsTest, EmptyVocabularyBadFilesAndBadRows) {
  dbow2::Vocabulary empty;
  EXPECT_TRUE(empty.empty());
  EXPECT_EQ(testing::ErrorCodeOf([&] { empty.size(); }), ErrorCode::kFailedPrecondition);
  EXPECT_FALSE(empty.loadFromTextFile("/nonexistent/ORBvoc.txt"));
  EXPECT_NE(empty.last_error().find("/nonexistent/ORBvoc.txt"), std::string::npos);
  testing::TempDir dir;
  const std::string path = (dir.path() / "v.hbrb").string();
  SaveVocabulary(*testing::RandomTestVocabulary(4), path, VocabularyFormat::kNative);
  const dbow2::Vocabulary local = dbow2::Vocabulary::FromFile(path);
  std::vector<cv::Mat> rows = {cv::Mat(1, 31, CV_8U, cv::Scalar(0))};
  dbow2::BowVector bow;
  EXPECT_EQ(testing::ErrorCodeOf([&] { local.transform(rows, bow); }), ErrorCode::kInvalidArgument);
}

TEST(PinnedVocabularyTest, AnAnswerOfAnotherVocabularyIsReportedUntilRepinned) {
  const VocabularyPtr first = testing::RandomTestVocabulary(11);
  testing::ClientTestServer server(first);
  Connection connection = Connection::Open(server.Options());
  const dbow2::Vocabulary remote = dbow2::Vocabulary::Remote(connection);
  const std::vector<std::uint8_t> packed = testing::RandomDescriptors(200, 9);
  dbow2::BowVector before;
  remote.transform(packed.data(), 200, before);
  client::KeyFrameDatabaseClient keyframes(connection, "map");
  keyframes.add(1, before);

  const std::uint32_t second = server.SwapVocabulary(77);
  ASSERT_NE(second, first->checksum());
  dbow2::BowVector after;
  try {
    remote.transform(packed.data(), 200, after);
    ADD_FAILURE() << "no error for an answer of another vocabulary";
  } catch (const VocabularyChangedError& e) {
    EXPECT_EQ(e.pinned_checksum(), first->checksum());
    EXPECT_EQ(e.answered_checksum(), second);
    EXPECT_EQ(e.code(), ErrorCode::kFailedPrecondition);
    EXPECT_NE(std::string(e.what()).find("Repin"), std::string::npos);
  }
  EXPECT_TRUE(after.empty());
  // The keyframe database of the old vocabulary refuses the new words.
  EXPECT_EQ(testing::ErrorCodeOf([&] { keyframes.add(2, before); }),
            ErrorCode::kFailedPrecondition);
  // A new database cannot be opened under the old pin either.
  EXPECT_THROW(client::KeyFrameDatabaseClient(connection, "map2"), VocabularyChangedError);

  // Re-pinning on purpose adopts the new tree.
  EXPECT_EQ(connection.Repin().checksum, second);
  EXPECT_EQ(remote.checksum(), second);
  remote.transform(packed.data(), 200, after);
  BowVector expected;
  (*server).vocabulary().Get()->vocabulary->Transform(packed.data(), 200, &expected);
  ASSERT_EQ(after.size(), expected.size());
  client::KeyFrameDatabaseClient fresh(connection, "map2");
  fresh.add(1, after);
  EXPECT_EQ(fresh.size(), 1u);
}

TEST(ClientOptionsTest, CheckNamesTheField) {
  client::ClientOptions options;
  options.Check();
  options.max_attempts = 0;
  std::string message;
  EXPECT_EQ(testing::ErrorCodeOf([&] { options.Check(); }, &message), ErrorCode::kInvalidArgument);
  EXPECT_NE(message.find("max_attempts"), std::string::npos);
  options = {};
  options.tls_cert = "cert.pem";
  EXPECT_EQ(testing::ErrorCodeOf([&] { Connection::Open(options); }), ErrorCode::kInvalidArgument);
}

}  // namespace
}  // namespace hbrb
