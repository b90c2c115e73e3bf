// Training a folder locally (hbrb_train) and over the network (hbrb_client
// train against a real hbrb_server process) with the same options gives the
// same vocabulary, byte for byte, on real images.
#include <gtest/gtest.h>

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include "child_process.h"
#include "hbrb/core/vocabulary.h"
#include "hbrb/io/io.h"
#include "hbrb/util/files.h"
#include "hbrb/util/image_list.h"
#include "test_support.h"

namespace hbrb::testing {
namespace {

class TrainingIdentityTest : public ::testing::Test {
 protected:
  void SetUp() override {
    const std::filesystem::path folder = DataPath("train/bsds500");
    if (folder.empty()) GTEST_SKIP() << "shared data missing: train/bsds500";
    // A list file of 30 real images: both programs read list files.
    std::vector<std::string> images = ListImages({folder.string()});
    ASSERT_GE(images.size(), 30u);
    images.resize(30);
    list_ = (dir_.path() / "images.txt").string();
    std::ofstream list(list_);
    for (const std::string& image : images) list << image << "\n";
    list.close();
    const VocabularyPtr served = Vocabulary::FromSpec(FullTreeSpec(4, 2, 3), "served");
    served_path_ = (dir_.path() / "served.hbrb").string();
    SaveVocabulary(*served, served_path_, VocabularyFormat::kNative);
  }

  // Trains with `options` both ways; returns {local, network} file bytes.
  std::pair<std::vector<std::uint8_t>, std::vector<std::uint8_t>> TrainBothWays(
      const ServerChild& server, const std::string& name, const std::vector<std::string>& options) {
    const std::string local = (dir_.path() / (name + "-local.hbrb")).string();
    const std::string network = (dir_.path() / (name + "-network.hbrb")).string();
    std::vector<std::string> train = {
        ProgramPath("hbrb_train"), "--images", list_, "-o", local, "--quiet"};
    train.insert(train.end(), options.begin(), options.end());
    const CommandResult trained = RunCommand(train);
    EXPECT_EQ(trained.exit_code, 0) << trained.output;
    std::vector<std::string> client = {ProgramPath("hbrb_client"),
                                       "--server",
                                       server.address(),
                                       "train",
                                       "--images",
                                       list_,
                                       "--out",
                                       network};
    client.insert(client.end(), options.begin(), options.end());
    const CommandResult uploaded = RunCommand(client);
    EXPECT_EQ(uploaded.exit_code, 0) << uploaded.output;
    if (trained.exit_code != 0 || uploaded.exit_code != 0) return {};
    return {ReadFileBytes(local), ReadFileBytes(network)};
  }

  TempDir dir_;
  std::string list_;
  std::string served_path_;
};

TEST_F(TrainingIdentityTest, LocalAndNetworkTrainingGiveTheSameBytes) {
  ServerChild server(served_path_, (dir_.path() / "data").string());
  ASSERT_TRUE(server.started()) << server.process().RestOfOutput();
  struct Case {
    std::string name;
    std::vector<std::string> options;
  };
  const std::vector<Case> cases = {
      {"consistent", {"--k", "6", "--L", "3", "--clusterer", "consistent", "--seed", "5"}},
      {"hbrb", {"--k", "5", "--L", "3", "--clusterer", "hbrb", "--seed", "12345678901"}},
      // Extraction options travel with the client's extraction, not the job.
      {"kmajority-orb",
       {"--k", "4", "--L", "3", "--clusterer", "kmajority", "--seed", "2", "--features", "400",
        "--levels", "6", "--scale-factor", "1.3", "--distribute", "--upscale", "1.5"}},
  };
  std::vector<std::uint8_t> first;
  for (const Case& c : cases) {
    SCOPED_TRACE(c.name);
    const auto [local, network] = TrainBothWays(server, c.name, c.options);
    ASSERT_FALSE(local.empty());
    EXPECT_TRUE(local == network) << "local " << local.size() << " bytes, network "
                                  << network.size() << " bytes";
    // The vocabulary is a real one: it has the words asked for.
    const VocabularyPtr vocabulary =
        LoadVocabulary((dir_.path() / (c.name + "-local.hbrb")).string()).vocabulary;
    EXPECT_GT(vocabulary->num_words(), 10u);
    if (first.empty()) {
      first = local;
    } else {
      EXPECT_FALSE(local == first) << "the options made no difference";
    }
  }
  EXPECT_EQ(server.Stop(), 0);
}

}  // namespace
}  // namespace hbrb::testing
