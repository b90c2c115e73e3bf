// A server restarted on the same vocabulary in another format keeps serving
// its durable databases: real hbrb_server, hbrb_convert and hbrb_client
// processes, one restart per format.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <sstream>
#include <string>
#include <vector>

#include "child_process.h"
#include "hbrb/io/io.h"
#include "test_support.h"

namespace hbrb::testing {
namespace {

std::string Hex(std::uint32_t value) {
  char text[16];
  std::snprintf(text, sizeof(text), "%08x", value);
  return text;
}

// "ENTRY  SCORE  METADATA" lines of `db query`: the entry ids and scores.
std::vector<std::pair<std::string, double>> Hits(const std::string& output) {
  std::vector<std::pair<std::string, double>> hits;
  std::istringstream lines(output);
  std::string line;
  while (std::getline(lines, line)) {
    std::istringstream fields(line);
    std::string entry;
    double score = 0;
    if (fields >> entry >> score) hits.emplace_back(entry, score);
  }
  return hits;
}

TEST(IdentityRestart, DatabasesSurviveARestartOnEveryFormat) {
  TempDir dir;
  // A full L1 / TF-IDF tree (every format holds it) in DBoW2 order, with
  // weights that neither 6 decimal digits nor binary32 hold exactly.
  TreeSpec spec = FullTreeSpec(8, 3, 11);
  for (NodeRecord& node : spec.nodes) {
    if (node.is_leaf) node.weight = std::log(2.0 + node.id) / 3.0;
  }
  const VocabularyPtr vocabulary = Vocabulary::FromSpec(spec, "spec");
  const std::string identity = Hex(vocabulary->checksum());
  const std::string native = (dir.path() / "v.hbrb").string();
  SaveVocabulary(*vocabulary, native, VocabularyFormat::kNative);
  std::vector<std::string> images;
  for (int i = 0; i < 4; ++i) {
    cv::Mat image(240, 320, CV_8UC1);
    cv::randu(image, 0, 255);
    images.push_back((dir.path() / ("frame" + std::to_string(i) + ".png")).string());
    cv::imwrite(images.back(), image);
  }
  const std::string data_dir = (dir.path() / "data").string();
  auto client = [](const ServerChild& server, std::vector<std::string> args) {
    args.insert(args.begin(), {ProgramPath("hbrb_client"), "--server", server.address()});
    return RunCommand(args);
  };

  std::vector<std::pair<std::string, double>> first_hits;
  {
    ServerChild server(native, data_dir);
    ASSERT_TRUE(server.started()) << server.process().RestOfOutput();
    ASSERT_EQ(client(server, {"db", "create", "map"}).exit_code, 0);
    CommandResult added = client(server, {"db", "add", "map", images[0], images[1], images[2]});
    ASSERT_EQ(added.exit_code, 0) << added.output;
    CommandResult query = client(server, {"db", "query", "map", images[1], "--top", "2"});
    ASSERT_EQ(query.exit_code, 0) << query.output;
    first_hits = Hits(query.output);
    ASSERT_EQ(first_hits.size(), 2u) << query.output;
    EXPECT_EQ(first_hits[0].first, "1");
    EXPECT_EQ(server.Stop(), 0);
  }

  std::string previous = native;
  std::size_t entries = 3;
  for (const char* name : {"v.txt", "v.fbow", "v.yml.gz", "v.dbow3", "v.bin", "v.yaml", "w.hbrb"}) {
    SCOPED_TRACE(name);
    const std::string next = (dir.path() / name).string();
    CommandResult converted = RunCommand({ProgramPath("hbrb_convert"), previous, next});
    ASSERT_EQ(converted.exit_code, 0) << converted.output;
    // "IN (..., identity X) -> OUT (..., identity X)".
    EXPECT_NE(converted.output.find("identity " + identity + ") -> " + next), std::string::npos)
        << converted.output;
    EXPECT_NE(converted.output.find("identity " + identity + "): "), std::string::npos)
        << converted.output;

    ServerChild server(next, data_dir);
    ASSERT_TRUE(server.started()) << server.process().RestOfOutput();
    CommandResult info = client(server, {"info"});
    EXPECT_NE(info.output.find(identity), std::string::npos) << info.output;
    CommandResult list = client(server, {"db", "list"});
    ASSERT_EQ(list.exit_code, 0) << list.output;
    EXPECT_NE(
        list.output.find("map  " + std::to_string(entries) + " entries  vocabulary " + identity),
        std::string::npos)
        << list.output;
    EXPECT_EQ(list.output.find("other vocabulary"), std::string::npos) << list.output;
    // Queries answer as before (binary32 weights move scores by ~1e-7).
    CommandResult query = client(server, {"db", "query", "map", images[1], "--top", "2"});
    ASSERT_EQ(query.exit_code, 0) << query.output;
    const auto hits = Hits(query.output);
    ASSERT_EQ(hits.size(), first_hits.size()) << query.output;
    for (std::size_t i = 0; i < hits.size(); ++i) {
      EXPECT_EQ(hits[i].first, first_hits[i].first);
      EXPECT_NEAR(hits[i].second, first_hits[i].second, 1e-5);
    }
    // And the database takes new entries.
    CommandResult added = client(server, {"db", "add", "map", images[3]});
    EXPECT_EQ(added.exit_code, 0) << added.output;
    EXPECT_EQ(added.output, std::to_string(entries) + "\n");
    ++entries;
    EXPECT_EQ(server.Stop(), 0);
    previous = next;
  }

  // A different vocabulary is still told apart.
  TreeSpec other = spec;
  other.nodes[0].descriptor[0] ^= 0x80;
  const std::string other_path = (dir.path() / "other.hbrb").string();
  SaveVocabulary(*Vocabulary::FromSpec(other, "other"), other_path, VocabularyFormat::kNative);
  ServerChild server(other_path, data_dir);
  ASSERT_TRUE(server.started()) << server.process().RestOfOutput();
  CommandResult list = client(server, {"db", "list"});
  EXPECT_NE(list.output.find("other vocabulary"), std::string::npos) << list.output;
  EXPECT_NE(client(server, {"db", "query", "map", images[1]}).exit_code, 0);
  EXPECT_EQ(server.Stop(), 0);
}

}  // namespace
}  // namespace hbrb::testing
