// hbrb_convert and hbrb_inspect run as processes.
#include <sys/wait.h>

#include <cstdio>
#include <fstream>
#include <sstream>
#include <string>

#include "formats_test_util.h"

namespace hbrb::testing {
namespace {

struct RunResult {
  int exit_code = -1;
  std::string out;
  std::string err;
};

std::string Slurp(const std::filesystem::path& path) {
  std::ifstream in(path, std::ios::binary);
  std::stringstream buffer;
  buffer << in.rdbuf();
  return buffer.str();
}

RunResult RunTool(const TempDir& dir, const std::string& command) {
  const auto out = dir.path() / "stdout";
  const auto err = dir.path() / "stderr";
  int status = std::system((command + " >" + out.string() + " 2>" + err.string()).c_str());
  RunResult result;
  if (status != -1 && WIFEXITED(status)) result.exit_code = WEXITSTATUS(status);
  result.out = Slurp(out);
  result.err = Slurp(err);
  return result;
}

std::string Quote(const std::filesystem::path& path) {
  std::string quoted = "'";
  quoted += path.string();
  quoted += '\'';
  return quoted;
}

class ToolsTest : public ::testing::Test {
 protected:
  void SetUp() override {
    spec_ = RoundWeightsFor(RandomTreeSpec(5, 3, 123, true), VocabularyFormat::kOrbSlamText);
    vocabulary_ = Build(spec_);
    input_ = dir_.path() / "in.txt";
    SaveVocabulary(*vocabulary_, input_.string(), VocabularyFormat::kOrbSlamText);
  }
  TempDir dir_;
  TreeSpec spec_;
  VocabularyPtr vocabulary_;
  std::filesystem::path input_;
};

TEST_F(ToolsTest, ConvertByExtensionAndByOption) {
  const auto bin = dir_.path() / "out.bin";
  RunResult r =
      RunTool(dir_, std::string(HBRB_CONVERT_PATH) + " " + Quote(input_) + " " + Quote(bin));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_EQ(LoadVocabulary(bin.string()).format, VocabularyFormat::kOrbSlamBinary);
  EXPECT_EQ(LoadVocabulary(bin.string()).vocabulary->checksum(),
            Build(RoundWeightsFor(spec_, VocabularyFormat::kOrbSlamBinary))->checksum());

  const auto native = dir_.path() / "out.any";
  r = RunTool(dir_, std::string(HBRB_CONVERT_PATH) + " " + Quote(bin) + " " + Quote(native) +
                        " --to native");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_EQ(LoadVocabulary(native.string()).format, VocabularyFormat::kNative);

  const auto text = dir_.path() / "out.dat";
  r = RunTool(dir_, std::string(HBRB_CONVERT_PATH) + " " + Quote(native) + " " + Quote(text) +
                        " --to orbslam-txt");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_EQ(ReadFileBytes(text.string()), ReadFileBytes(input_.string()));
}

TEST_F(ToolsTest, InspectPrintsTheTree) {
  RunResult r = RunTool(dir_, std::string(HBRB_INSPECT_PATH) + " " + Quote(input_));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.out.find("format: orbslam-txt"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("k: 5\n"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("L: 3\n"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("nodes: " + std::to_string(vocabulary_->num_nodes()) + "\n"),
            std::string::npos)
      << r.out;
  EXPECT_NE(r.out.find("words: " + std::to_string(vocabulary_->num_words()) + "\n"),
            std::string::npos);
  EXPECT_NE(r.out.find("dead words: " + std::to_string(vocabulary_->Stats().dead_words) + "\n"),
            std::string::npos);
  char checksum[16];
  std::snprintf(checksum, sizeof(checksum), "%08x", vocabulary_->checksum());
  EXPECT_NE(r.out.find(std::string("checksum: ") + checksum), std::string::npos) << r.out;
}

TEST_F(ToolsTest, CorruptInputFailsNamingTheFile) {
  std::vector<std::uint8_t> bytes = ReadFileBytes(input_.string());
  const auto corrupt = dir_.path() / "corrupt.txt";
  std::string text(bytes.begin(), bytes.end());
  text.insert(text.find('\n', text.find('\n') + 1), " 999");  // An extra field on line 2.
  WriteFileAtomically(corrupt.string(), text.data(), text.size());
  for (const std::string& command : {std::string(HBRB_INSPECT_PATH) + " " + Quote(corrupt),
                                     std::string(HBRB_CONVERT_PATH) + " " + Quote(corrupt) + " " +
                                         Quote(dir_.path() / "never.bin")}) {
    RunResult r = RunTool(dir_, command);
    EXPECT_NE(r.exit_code, 0) << command;
    EXPECT_NE(r.exit_code, -1) << "crashed: " << command;
    EXPECT_NE(r.err.find(corrupt.string() + ": line 2"), std::string::npos) << r.err;
  }
  EXPECT_FALSE(std::filesystem::exists(dir_.path() / "never.bin"));
  RunResult missing =
      RunTool(dir_, std::string(HBRB_INSPECT_PATH) + " " + Quote(dir_.path() / "missing.voc"));
  EXPECT_EQ(missing.exit_code, 1);
  EXPECT_NE(missing.err.find("missing.voc"), std::string::npos);
}

TEST_F(ToolsTest, UsageAndHelp) {
  for (const char* tool : {HBRB_CONVERT_PATH, HBRB_INSPECT_PATH}) {
    RunResult help = RunTool(dir_, std::string(tool) + " --help");
    EXPECT_EQ(help.exit_code, 0);
    EXPECT_NE(help.out.find("usage:"), std::string::npos);
    RunResult bad = RunTool(dir_, std::string(tool));
    EXPECT_EQ(bad.exit_code, 2);
    EXPECT_NE(bad.err.find("usage:"), std::string::npos);
  }
  RunResult bad_format = RunTool(dir_, std::string(HBRB_CONVERT_PATH) + " " + Quote(input_) + " " +
                                           Quote(dir_.path() / "x") + " --to yaml");
  EXPECT_EQ(bad_format.exit_code, 2);
  EXPECT_NE(bad_format.err.find("orbslam-bin"), std::string::npos) << bad_format.err;
}

}  // namespace
}  // namespace hbrb::testing
