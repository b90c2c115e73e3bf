// hbrb_client --json and hbrb_inspect --json through the real programs: every
// document parses (nlohmann-json) and its values are the library's.
#include <gtest/gtest.h>

#include <cstdio>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <string>
#include <vector>

#include "child_process.h"
#include "hbrb/client/images.h"
#include "hbrb/io/io.h"
#include "test_support.h"

namespace hbrb::testing {
namespace {

using nlohmann::json;

std::string Hex(std::uint32_t value) {
  char text[16];
  std::snprintf(text, sizeof(text), "%08x", value);
  return text;
}

// Runs a program, expects `exit_code`, parses its whole stdout as JSON.
json RunJson(std::vector<std::string> args, int exit_code = 0) {
  CommandResult result = RunCommand(args, /*with_stderr=*/false);
  EXPECT_EQ(result.exit_code, exit_code) << args[1] << ": " << result.output;
  try {
    return json::parse(result.output);
  } catch (const json::exception& e) {
    ADD_FAILURE() << "not JSON (" << e.what() << "): " << result.output;
    return json();
  }
}

class ClientJsonTest : public ::testing::Test {
 protected:
  void SetUp() override {
    vocabulary_ = Vocabulary::FromSpec(FullTreeSpec(8, 3, 21), "spec");
    vocab_path_ = (dir_.path() / "vocab.hbrb").string();
    SaveVocabulary(*vocabulary_, vocab_path_, VocabularyFormat::kNative);
    std::filesystem::create_directories(dir_.path() / "frames");
    for (int i = 0; i < 3; ++i) {
      cv::Mat image(240, 320, CV_8UC1);
      cv::randu(image, 0, 255);
      const std::string name = std::to_string(i) + ".png";
      images_.push_back((dir_.path() / "frames" / name).string());
      cv::imwrite(images_.back(), image);
    }
  }
  json Client(const ServerChild& server, std::vector<std::string> args, int exit_code = 0) {
    args.insert(args.begin(), {ProgramPath("hbrb_client"), "--server", server.address()});
    args.push_back("--json");  // A global option after the command.
    return RunJson(args, exit_code);
  }
  TempDir dir_;
  VocabularyPtr vocabulary_;
  std::string vocab_path_;
  std::vector<std::string> images_;
};

TEST_F(ClientJsonTest, EveryCommandPrintsTheLibrarysValues) {
  ServerChild server(vocab_path_, (dir_.path() / "data").string());
  ASSERT_TRUE(server.started()) << server.process().RestOfOutput();

  json info = Client(server, {"info"});
  EXPECT_EQ(info["k"], vocabulary_->k());
  EXPECT_EQ(info["L"], vocabulary_->L());
  EXPECT_EQ(info["words"], vocabulary_->num_words());
  EXPECT_EQ(info["nodes"], vocabulary_->num_nodes());
  EXPECT_EQ(info["dead_words"], vocabulary_->Stats().dead_words);
  EXPECT_EQ(info["scoring"], ScoringName(vocabulary_->scoring()));
  EXPECT_EQ(info["weighting"], WeightingName(vocabulary_->weighting()));
  EXPECT_EQ(info["checksum"], Hex(vocabulary_->checksum()));
  EXPECT_EQ(info["format"], "native");
  // The text output names the enums the same way.
  CommandResult text =
      RunCommand({ProgramPath("hbrb_client"), "--server", server.address(), "info"});
  EXPECT_NE(text.output.find(std::string("scoring     ") + ScoringName(vocabulary_->scoring())),
            std::string::npos)
      << text.output;

  EXPECT_EQ(Client(server, {"health"})["status"], "SERVING");

  // transform: the words and values of the library's Transform.
  json transform = Client(server, {"transform", images_[0], images_[1]});
  ASSERT_EQ(transform["images"].size(), 2u);
  for (std::size_t i = 0; i < 2; ++i) {
    const std::vector<std::uint8_t> descriptors = client::ImageDescriptors(images_[i]);
    BowVector bow;
    vocabulary_->Transform(descriptors.data(), descriptors.size() / 32, &bow);
    const json& image = transform["images"][i];
    EXPECT_EQ(image["image"], images_[i]);
    EXPECT_EQ(image["descriptors"], descriptors.size() / 32);
    EXPECT_EQ(image["vocabulary"], Hex(vocabulary_->checksum()));
    ASSERT_EQ(image["bow"].size(), bow.size());
    ASSERT_EQ(image["words"], bow.size());
    for (std::size_t j = 0; j < bow.size(); ++j) {
      EXPECT_EQ(image["bow"][j]["word"], bow[j].word);
      EXPECT_EQ(image["bow"][j]["value"].get<double>(), bow[j].value);
    }
  }
  // --stream: the same answers as messages of one stream.
  EXPECT_EQ(Client(server, {"transform", "--stream", images_[0], images_[1]}), transform);

  json score = Client(server, {"score", images_[0], images_[0]});
  EXPECT_NEAR(score["score"].get<double>(), 1.0, 1e-12);

  // Databases.
  json created = Client(server, {"db", "create", "map"});
  EXPECT_EQ(created["created"]["name"], "map");
  EXPECT_EQ(created["created"]["vocabulary"], Hex(vocabulary_->checksum()));
  json added = Client(server, {"db", "add", "map", images_[0], images_[1], images_[2]});
  ASSERT_EQ(added["added"].size(), 3u);
  for (std::size_t i = 0; i < 3; ++i) {
    EXPECT_EQ(added["added"][i]["entry"], i);
    EXPECT_EQ(added["added"][i]["image"], images_[i]);
  }
  json db = Client(server, {"db", "info", "map"});
  EXPECT_EQ(db["entries"], 3);
  EXPECT_EQ(db["next_entry_id"], 3);
  EXPECT_EQ(db["usable"], true);
  json list = Client(server, {"db", "list"});
  ASSERT_EQ(list["databases"].size(), 1u);
  EXPECT_EQ(list["databases"][0]["name"], "map");
  EXPECT_TRUE(list["unavailable"].empty());
  json query = Client(server, {"db", "query", "map", images_[1], "--top", "2"});
  ASSERT_EQ(query["results"].size(), 2u);
  EXPECT_EQ(query["results"][0]["entry"], 1);
  EXPECT_NEAR(query["results"][0]["score"].get<double>(), 1.0, 1e-12);
  EXPECT_EQ(query["results"][0]["metadata"], images_[1]);
  EXPECT_EQ(query["results"][0]["timestamp"], 1.0);
  EXPECT_EQ(Client(server, {"db", "erase", "map", "2"})["erased"], 2);
  EXPECT_EQ(Client(server, {"db", "info", "map"})["entries"], 2);
  EXPECT_EQ(Client(server, {"db", "drop", "map"})["dropped"], "map");

  // Loops over a folder.
  json loops = Client(server, {"loops", "--images", (dir_.path() / "frames").string()});
  EXPECT_EQ(loops["frames"], 3);
  std::size_t counted = 0;
  for (const auto& [status, count] : loops["statuses"].items()) counted += count.get<std::size_t>();
  EXPECT_EQ(counted, 3u);
  EXPECT_EQ(loops["statuses"]["loop"], loops["loops"].size());

  // Training: a job, its listing, download in another format, activation.
  json trained = Client(server, {"train", "--images", (dir_.path() / "frames").string(), "--k", "4",
                                 "--L", "2", "--out", (dir_.path() / "t.fbow").string()});
  const std::string job = trained["job"]["id"];
  EXPECT_EQ(trained["job"]["state"], "succeeded");
  EXPECT_EQ(trained["job"]["k"], 4);
  LoadedVocabulary downloaded = LoadVocabulary((dir_.path() / "t.fbow").string());
  EXPECT_EQ(downloaded.format, VocabularyFormat::kFbow);
  EXPECT_EQ(trained["file"]["identity"], Hex(downloaded.vocabulary->checksum()));
  EXPECT_EQ(trained["job"]["checksum"], Hex(downloaded.vocabulary->checksum()));
  EXPECT_EQ(trained["job"]["words"], downloaded.vocabulary->num_words());
  json jobs = Client(server, {"jobs"});
  ASSERT_EQ(jobs["jobs"].size(), 1u);
  EXPECT_EQ(jobs["jobs"][0]["id"], job);
  EXPECT_EQ(Client(server, {"job", job})["state"], "succeeded");
  json download =
      Client(server, {"download", "--job", job, "--out", (dir_.path() / "t.yml.gz").string()});
  EXPECT_EQ(download["format"], "yaml");
  EXPECT_EQ(download["gzip"], true);
  EXPECT_EQ(download["identity"], Hex(downloaded.vocabulary->checksum()));
  EXPECT_EQ(LoadVocabulary((dir_.path() / "t.yml.gz").string()).vocabulary->checksum(),
            downloaded.vocabulary->checksum());
  json activated = Client(server, {"activate", job});
  EXPECT_EQ(activated["serving"], Hex(downloaded.vocabulary->checksum()));
  EXPECT_EQ(Client(server, {"info"})["checksum"], Hex(downloaded.vocabulary->checksum()));
  json cancelled = Client(server, {"cancel", job});
  EXPECT_EQ(cancelled["id"], job);
  EXPECT_EQ(cancelled["state"], "succeeded");  // Finished jobs stay as they are.
  EXPECT_EQ(server.Stop(), 0);
}

TEST_F(ClientJsonTest, InspectPrintsTheLibrarysValues) {
  const std::string path = (dir_.path() / "v.yml.gz").string();
  SaveVocabulary(*vocabulary_, path, VocabularyFormat::kYaml);
  json inspect = RunJson({ProgramPath("hbrb_inspect"), path, "--json"});
  const TreeStats stats = vocabulary_->Stats();
  EXPECT_EQ(inspect["format"], "yaml");
  EXPECT_EQ(inspect["gzip"], true);
  EXPECT_EQ(inspect["k"], vocabulary_->k());
  EXPECT_EQ(inspect["L"], vocabulary_->L());
  EXPECT_EQ(inspect["scoring"], ScoringName(vocabulary_->scoring()));
  EXPECT_EQ(inspect["weighting"], WeightingName(vocabulary_->weighting()));
  EXPECT_EQ(inspect["nodes"], vocabulary_->num_nodes());
  EXPECT_EQ(inspect["words"], vocabulary_->num_words());
  EXPECT_EQ(inspect["dead_words"], stats.dead_words);
  EXPECT_EQ(inspect["nodes_at_depth"].get<std::vector<std::size_t>>(), stats.nodes_at_depth);
  EXPECT_EQ(inspect["words_at_depth"].get<std::vector<std::size_t>>(), stats.words_at_depth);
  EXPECT_EQ(inspect["checksum"], Hex(vocabulary_->checksum()));
  EXPECT_EQ(inspect["memory_bytes"], vocabulary_->memory_bytes());
}

// Folders: transform and db add take them as every command does, loops uses
// a dataset folder's images/ and refuses fewer than two frames.
TEST_F(ClientJsonTest, FoldersGiveTheirFrames) {
  ServerChild server(vocab_path_, (dir_.path() / "data").string());
  ASSERT_TRUE(server.started()) << server.process().RestOfOutput();
  const std::string frames = (dir_.path() / "frames").string();
  json transform = Client(server, {"transform", frames});
  ASSERT_EQ(transform["images"].size(), images_.size());
  for (std::size_t i = 0; i < images_.size(); ++i) {
    EXPECT_EQ(transform["images"][i]["image"], images_[i]);
  }
  Client(server, {"db", "create", "folder"});
  json added = Client(server, {"db", "add", "folder", frames});
  ASSERT_EQ(added["added"].size(), images_.size());
  EXPECT_EQ(added["added"][2]["image"], images_[2]);

  // A dataset folder: the ground truth beside images/ is not a frame.
  const std::filesystem::path dataset = dir_.path() / "dataset";
  std::filesystem::create_directories(dataset / "images");
  cv::imwrite((dataset / "ground_truth.bmp").string(), cv::Mat::zeros(3, 3, CV_8UC1));
  for (std::size_t i = 0; i < images_.size(); ++i) {
    std::filesystem::copy_file(images_[i], dataset / "images" / (std::to_string(i + 1) + ".png"));
  }
  json loops = Client(server, {"loops", "--images", dataset.string()});
  EXPECT_EQ(loops["frames"], images_.size());

  // One image (the ground truth alone): an error saying what was found where.
  const std::filesystem::path lonely = dir_.path() / "lonely";
  std::filesystem::create_directories(lonely);
  cv::imwrite((lonely / "ground_truth.bmp").string(), cv::Mat::zeros(3, 3, CV_8UC1));
  CommandResult refused = RunCommand(
      {ProgramPath("hbrb_client"), "--server", server.address(), "loops", "--images", lonely});
  EXPECT_EQ(refused.exit_code, 5) << refused.output;
  EXPECT_NE(refused.output.find("found 1 image (ground_truth.bmp) in " + lonely.string()),
            std::string::npos)
      << refused.output;
  EXPECT_NE(refused.output.find("at least two frames"), std::string::npos) << refused.output;
  EXPECT_EQ(refused.output.find(" loops in "), std::string::npos) << refused.output;

  // The real dataset folder gives its 84 frames.
  const std::filesystem::path rtabmap = DataPath("eval/rtabmap-loops");
  if (!rtabmap.empty()) {
    json real = Client(
        server, {"loops", "--images", rtabmap.string(), "--max-features", "150", "--no-geometry"});
    EXPECT_EQ(real["frames"], 84);
  }
  EXPECT_EQ(server.Stop(), 0);
}

}  // namespace
}  // namespace hbrb::testing
