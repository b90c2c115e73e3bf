// hbrb_convert, hbrb_inspect, hbrb_train and hbrb_eval run as processes: their
// results and their command lines (CLI11).
#include <sys/wait.h>

#include <chrono>
#include <cstdio>
#include <fstream>
#include <nlohmann/json.hpp>
#include <random>
#include <sstream>
#include <string>

#include "formats_test_util.h"
#include "hbrb/train/descriptor_file.h"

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
    // Weights binary32 holds, so that every format keeps them exactly.
    spec_ = RoundWeightsFor(RandomTreeSpec(5, 3, 123, true), VocabularyFormat::kOrbSlamBinary);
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

// Every format by extension, gzipped or not: the identity printed for the
// input and for the output is the library's, and equal.
TEST_F(ToolsTest, ConvertWritesEveryFormatAndPrintsTheIdentity) {
  // FBoW holds L1 / TF-IDF trees with a leaf at depth L.
  const VocabularyPtr full =
      Build(RoundWeightsFor(FullTreeSpec(4, 3, 5), VocabularyFormat::kOrbSlamBinary));
  const auto input = dir_.path() / "full.hbrb";
  SaveVocabulary(*full, input.string(), VocabularyFormat::kNative);
  char identity[16];
  std::snprintf(identity, sizeof(identity), "%08x", full->checksum());
  auto previous = input;
  for (const char* name : {"a.txt", "a.bin", "a.yml", "a.yaml.gz", "a.fbow", "a.dbow3",
                           "a.dbow3.gz", "a.txt.gz", "b.hbrb"}) {
    const auto out = dir_.path() / name;
    RunResult r =
        RunTool(dir_, std::string(HBRB_CONVERT_PATH) + " " + Quote(previous) + " " + Quote(out));
    ASSERT_EQ(r.exit_code, 0) << name << ": " << r.err;
    LoadedVocabulary loaded = LoadVocabulary(out.string());
    EXPECT_EQ(loaded.format, FormatFromExtension(name)) << name;
    EXPECT_EQ(loaded.gzipped, IsGzipPath(name)) << name;
    EXPECT_EQ(loaded.vocabulary->checksum(), full->checksum()) << name;
    EXPECT_EQ(ReadFileBytes(out.string()),
              SerializeVocabulary(*full, FormatFromExtension(name), IsGzipPath(name)))
        << name;
    // "IN (format, identity X) -> OUT (format, identity X)".
    const std::string expected_out = std::string("(") + FormatName(loaded.format) +
                                     (loaded.gzipped ? ", gzip" : "") + ", identity " + identity +
                                     ")";
    EXPECT_NE(r.out.find(out.string() + " " + expected_out), std::string::npos) << r.out;
    EXPECT_NE(r.out.find(std::string("identity ") + identity + ") ->"), std::string::npos) << r.out;
    EXPECT_EQ(r.out.find("note:"), std::string::npos) << r.out;
    previous = out;
  }
  // FBoW refuses what it cannot hold, naming why, and writes nothing.
  const auto l2 = dir_.path() / "l2.hbrb";
  TreeSpec spec = FullTreeSpec(3, 2, 9);
  spec.scoring = ScoringType::kL2;
  SaveVocabulary(*Build(spec), l2.string(), VocabularyFormat::kNative);
  RunResult r = RunTool(dir_, std::string(HBRB_CONVERT_PATH) + " " + Quote(l2) + " " +
                                  Quote(dir_.path() / "l2.fbow"));
  EXPECT_EQ(r.exit_code, 2) << r.err;
  EXPECT_NE(r.err.find("FBoW"), std::string::npos) << r.err;
  EXPECT_FALSE(std::filesystem::exists(dir_.path() / "l2.fbow"));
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
                                           Quote(dir_.path() / "x") + " --to yml");
  EXPECT_EQ(bad_format.exit_code, 2);
  EXPECT_NE(bad_format.err.find("orbslam-bin"), std::string::npos) << bad_format.err;
}

// A descriptor file of `images` x 200 random descriptors: training on it
// takes milliseconds.
std::filesystem::path RandomDescriptorFile(const TempDir& dir, int images = 20) {
  std::mt19937 random(11);
  TrainingSet set;
  std::vector<std::uint8_t> descriptors(200 * 32);
  for (int i = 0; i < images; ++i) {
    for (std::uint8_t& byte : descriptors) byte = static_cast<std::uint8_t>(random());
    set.AddImage(descriptors.data(), 200);
  }
  const auto path = dir.path() / "random.desc";
  WriteDescriptorFile(path.string(), set);
  return path;
}

// A folder with images, to show that a bad command line is refused before
// any extraction: opencv-doc's samples (installed by scripts/install_deps.sh),
// else the shared training images, else none.
std::filesystem::path SomeImages() {
  const std::filesystem::path samples = "/usr/share/doc/opencv-doc/examples/data";
  if (std::filesystem::exists(samples)) return samples;
  return DataDir() / "train";
}

TEST_F(ToolsTest, HelpAndVersionOfEveryTool) {
  for (const char* tool : {HBRB_CONVERT_PATH, HBRB_INSPECT_PATH, HBRB_TRAIN_PATH, HBRB_EVAL_PATH,
                           HBRB_LOOP_EVAL_PATH}) {
    const std::string name = std::filesystem::path(tool).filename().string();
    for (const char* flag : {"-h", "--help"}) {
      RunResult help = RunTool(dir_, std::string(tool) + " " + flag);
      EXPECT_EQ(help.exit_code, 0) << tool << " " << flag << ": " << help.err;
      EXPECT_EQ(help.out.rfind("usage: " + name, 0), 0u) << help.out;
    }
    RunResult version = RunTool(dir_, std::string(tool) + " --version");
    EXPECT_EQ(version.exit_code, 0) << tool;
    EXPECT_EQ(version.out, name + " " + HBRB_TEST_VERSION + "\n");
  }
  RunResult loops = RunTool(dir_, std::string(HBRB_EVAL_PATH) + " loops --version");
  EXPECT_EQ(loops.exit_code, 0);
  EXPECT_EQ(loops.out, std::string("hbrb_eval loops ") + HBRB_TEST_VERSION + "\n");
}

TEST_F(ToolsTest, MisspeltFlagsAreRefusedWithASuggestion) {
  const auto images = SomeImages();
  const auto out = dir_.path() / "never.hbrb";
  struct Case {
    std::string command;
    std::string suggestion;
  };
  const std::vector<Case> cases = {
      {std::string(HBRB_TRAIN_PATH) + " --images " + Quote(images) + " --clusterr consistent -o " +
           Quote(out),
       "--clusterer"},
      {std::string(HBRB_CONVERT_PATH) + " " + Quote(input_) + " " + Quote(out) + " --too native",
       "--to"},
      {std::string(HBRB_EVAL_PATH) + " --vocab " + Quote(input_) + " --images " + Quote(images) +
           " --limt 3",
       "--limit"},
      {std::string(HBRB_LOOP_EVAL_PATH) + " --vocab " + Quote(input_) + " --alhpa=0.5", "--alpha"},
      {std::string(HBRB_EVAL_PATH) + " loops --vocab " + Quote(input_) + " --min-inlier 3",
       "--min-inliers"},
  };
  for (const Case& c : cases) {
    RunResult r = RunTool(dir_, c.command);
    EXPECT_EQ(r.exit_code, 2) << c.command << "\n" << r.err;
    EXPECT_NE(r.err.find("did you mean '" + c.suggestion + "'"), std::string::npos) << r.err;
    EXPECT_NE(r.err.find("usage:"), std::string::npos) << r.err;
  }
  EXPECT_FALSE(std::filesystem::exists(out));
}

TEST_F(ToolsTest, TrainTakesFlagEqualsValueAndFullSeeds) {
  const auto descriptors = RandomDescriptorFile(dir_);
  const auto out = dir_.path() / "small.hbrb";
  RunResult r =
      RunTool(dir_, std::string(HBRB_TRAIN_PATH) + " --descriptors=" + Quote(descriptors) +
                        " --k=3 --L=2 --clusterer=kmajority" +
                        " --seed=99999999999 --threads=1 --quiet -o " + Quote(out));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const LoadedVocabulary loaded = LoadVocabulary(out.string());
  EXPECT_EQ(loaded.format, VocabularyFormat::kNative);
  EXPECT_EQ(loaded.vocabulary->k(), 3);
  EXPECT_EQ(loaded.vocabulary->L(), 2);
  const std::string stats = Slurp(out.string() + ".stats.json");
  EXPECT_NE(stats.find("\"seed\": 99999999999,"), std::string::npos) << stats;
  EXPECT_NE(stats.find("\"clusterer\": \"kmajority\""), std::string::npos) << stats;

  // The same options with spaces give the same vocabulary.
  const auto again = dir_.path() / "again.hbrb";
  r = RunTool(dir_, std::string(HBRB_TRAIN_PATH) + " --descriptors " + Quote(descriptors) +
                        " --k 3 --L 2 --clusterer kmajority --seed 99999999999 --quiet" +
                        " --output " + Quote(again));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_EQ(ReadFileBytes(again.string()), ReadFileBytes(out.string()));
}

TEST_F(ToolsTest, NumbersOutOfRangeAreRefused) {
  const auto descriptors = RandomDescriptorFile(dir_, 2);
  const std::string train = std::string(HBRB_TRAIN_PATH) + " --descriptors " + Quote(descriptors) +
                            " -o " + Quote(dir_.path() / "x.hbrb");
  for (const char* bad :
       {"--threads -3", "--seed 99999999999999999999999", "--seed -1", "--k 300", "--k 1", "--L 11",
        "--threads 99999999999", "--max-iterations 0", "--tolerance -1", "--k 0x10", "--k ten",
        "--clusterer best", "--format yml", "--format fbow --scoring l2"}) {
    RunResult r = RunTool(dir_, train + " " + bad);
    EXPECT_EQ(r.exit_code, 2) << bad << ": " << r.err;
    EXPECT_FALSE(r.err.empty()) << bad;
  }
  EXPECT_FALSE(std::filesystem::exists(dir_.path() / "x.hbrb"));
  RunResult r = RunTool(
      dir_, std::string(HBRB_LOOP_EVAL_PATH) + " --vocab " + Quote(input_) + " --consistency 0");
  EXPECT_EQ(r.exit_code, 2) << r.err;
  EXPECT_NE(r.err.find("--consistency"), std::string::npos) << r.err;
  r = RunTool(dir_, std::string(HBRB_EVAL_PATH) + " --vocab " + Quote(input_) + " --images " +
                        Quote(SomeImages()) + " --levelsup 99");
  EXPECT_EQ(r.exit_code, 2) << r.err;
}

TEST_F(ToolsTest, TrainChecksItsOutputBeforeAnyWork) {
  const auto images = SomeImages();
  for (const std::string& out : {std::string("/nonexistent/dir/x.hbrb"),
                                 (dir_.path() / "served.ym").string(), dir_.path().string()}) {
    const auto start = std::chrono::steady_clock::now();
    RunResult r = RunTool(dir_, std::string(HBRB_TRAIN_PATH) + " --images " + Quote(images) +
                                    " --k 10 --L 4 -o " + out);
    const double seconds =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    EXPECT_EQ(r.exit_code, 2) << out << ": " << r.err;
    EXPECT_LT(seconds, 5.0) << out;
    EXPECT_EQ(r.err.find("extracting"), std::string::npos) << r.err;
    EXPECT_EQ(r.err.find("images:"), std::string::npos) << r.err;
    EXPECT_NE(r.err.find(out), std::string::npos) << r.err;
  }
  // An unknown extension lists the formats.
  RunResult r = RunTool(dir_, std::string(HBRB_TRAIN_PATH) + " --images " + Quote(images) + " -o " +
                                  Quote(dir_.path() / "served.ym"));
  EXPECT_NE(r.err.find(".hbrb native"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find(".dbow3 dbow3"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find(".bin orbslam-bin"), std::string::npos) << r.err;
  // The statistics file and a missing descriptor file are checked too.
  r = RunTool(dir_, std::string(HBRB_TRAIN_PATH) + " --images " + Quote(images) + " -o " +
                        Quote(dir_.path() / "x.hbrb") + " --stats /nonexistent/x.json");
  EXPECT_EQ(r.exit_code, 2) << r.err;
  EXPECT_NE(r.err.find("/nonexistent"), std::string::npos) << r.err;
  r = RunTool(dir_, std::string(HBRB_TRAIN_PATH) + " --images " + Quote(images) +
                        " --descriptors " + Quote(dir_.path() / "absent.desc") + " -o " +
                        Quote(dir_.path() / "x.hbrb"));
  EXPECT_EQ(r.exit_code, 1) << r.err;
  EXPECT_NE(r.err.find("absent.desc"), std::string::npos) << r.err;
  EXPECT_EQ(r.err.find("extracting"), std::string::npos) << r.err;
  EXPECT_FALSE(std::filesystem::exists(dir_.path() / "x.hbrb"));
}

TEST_F(ToolsTest, ConvertRefusesAnUnknownExtension) {
  const auto yml = dir_.path() / "served.ym";
  RunResult r =
      RunTool(dir_, std::string(HBRB_CONVERT_PATH) + " " + Quote(input_) + " " + Quote(yml));
  EXPECT_EQ(r.exit_code, 2) << r.err;
  EXPECT_NE(r.err.find(".txt orbslam-txt"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find(".fbow fbow"), std::string::npos) << r.err;
  EXPECT_FALSE(std::filesystem::exists(yml));
  // --to names the format of any file name, given as --to=FORMAT too.
  r = RunTool(dir_, std::string(HBRB_CONVERT_PATH) + " " + Quote(input_) + " " + Quote(yml) +
                        " --to=native");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_EQ(LoadVocabulary(yml.string()).format, VocabularyFormat::kNative);
  // An output folder that does not exist: refused before reading the input.
  r = RunTool(dir_, std::string(HBRB_CONVERT_PATH) + " " + Quote(dir_.path() / "absent.txt") +
                        " /nonexistent/dir/x.hbrb");
  EXPECT_EQ(r.exit_code, 2) << r.err;
  EXPECT_NE(r.err.find("/nonexistent/dir"), std::string::npos) << r.err;
}

TEST_F(ToolsTest, EvalChecksEveryInputFirst) {
  const auto images = SomeImages();
  // A missing second vocabulary fails at once, before the held-out images are
  // prepared.
  const auto start = std::chrono::steady_clock::now();
  RunResult r = RunTool(dir_, std::string(HBRB_EVAL_PATH) + " --vocab " + Quote(input_) + " " +
                                  Quote(dir_.path() / "absent.hbrb") + " --images " +
                                  Quote(images) + " --csv " + Quote(dir_.path() / "e.csv"));
  EXPECT_EQ(r.exit_code, 1) << r.err;
  EXPECT_LT(std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count(), 5.0);
  EXPECT_NE(r.err.find("absent.hbrb"), std::string::npos) << r.err;
  EXPECT_EQ(r.err.find("preparing"), std::string::npos) << r.err;
  r = RunTool(dir_, std::string(HBRB_EVAL_PATH) + " --vocab " + Quote(input_) + " --images " +
                        Quote(images) + " --csv /nonexistent/dir/e.csv");
  EXPECT_EQ(r.exit_code, 2) << r.err;
  EXPECT_EQ(r.err.find("preparing"), std::string::npos) << r.err;
  // A stats file that is not JSON is reported, naming it.
  std::ofstream(input_.string() + ".stats.json") << "{\"clusterer\": ";
  r = RunTool(dir_, std::string(HBRB_EVAL_PATH) + " --vocab " + Quote(input_) + " --images " +
                        Quote(images) + " --csv " + Quote(dir_.path() / "e.csv"));
  EXPECT_EQ(r.exit_code, 1) << r.err;
  EXPECT_NE(r.err.find(".stats.json"), std::string::npos) << r.err;
}

TEST_F(ToolsTest, EvalReadsTheTrainingStatistics) {
  const auto images = SomeImages();
  if (!std::filesystem::exists(images)) GTEST_SKIP() << "no images at " << images;
  const auto descriptors = RandomDescriptorFile(dir_);
  const auto vocabulary = dir_.path() / "small.hbrb";
  RunResult r =
      RunTool(dir_, std::string(HBRB_TRAIN_PATH) + " --descriptors " + Quote(descriptors) +
                        " --k 3 --L 2 --clusterer consistent" + " --quiet -o " + Quote(vocabulary));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  {
    // The summary ends with the identity of the vocabulary written.
    char identity[32];
    std::snprintf(identity, sizeof(identity), "identity %08x\n",
                  LoadVocabulary(vocabulary.string()).vocabulary->checksum());
    EXPECT_NE(r.out.find(identity), std::string::npos) << r.out;
  }
  const auto csv = dir_.path() / "eval.csv";
  r = RunTool(dir_, std::string(HBRB_EVAL_PATH) + " --vocab " + Quote(vocabulary) + " --images " +
                        Quote(images) + " --limit=2 --features 200 --random-pairs 1000" +
                        " --threads 1 --csv=" + Quote(csv));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.out.find("| small.hbrb | consistent | 2 | "), std::string::npos) << r.out;
  const std::string table = Slurp(csv);
  EXPECT_NE(table.find("\nsmall.hbrb,consistent,2,"), std::string::npos) << table;

  // --json: the same figures as one document, checked against the library
  // and the training statistics.
  r = RunTool(dir_, std::string(HBRB_EVAL_PATH) + " --vocab " + Quote(vocabulary) + " --images " +
                        Quote(images) + " --limit=2 --features 200 --random-pairs 1000" +
                        " --threads 1 --json --csv=" + Quote(csv));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const nlohmann::json document = nlohmann::json::parse(r.out);
  ASSERT_EQ(document["vocabularies"].size(), 1u);
  const nlohmann::json& row = document["vocabularies"][0];
  const VocabularyPtr trained = LoadVocabulary(vocabulary.string()).vocabulary;
  const nlohmann::json stats = nlohmann::json::parse(Slurp(vocabulary.string() + ".stats.json"));
  EXPECT_EQ(row["vocabulary"], "small.hbrb");
  EXPECT_EQ(row["clusterer"], "consistent");
  EXPECT_EQ(row["L"], trained->L());
  EXPECT_EQ(row["words"], trained->num_words());
  EXPECT_EQ(row["dead_words"], trained->Stats().dead_words);
  EXPECT_EQ(row["peak_rss_bytes"], stats["peak_rss_bytes"]);
  EXPECT_EQ(row["depths"].size(), static_cast<std::size_t>(trained->L()));
  EXPECT_EQ(document["queries"], 2);
  for (const char* rate : {"recall_at_1", "word_repeatability", "word_collision", "mrr"}) {
    EXPECT_GE(row[rate].get<double>(), 0.0) << rate;
    EXPECT_LE(row[rate].get<double>(), 1.0) << rate;
  }
  // The CSV of the same run holds the same recall.
  const std::string again = Slurp(csv);
  EXPECT_EQ(again, table);
  EXPECT_EQ(r.out.find("| small.hbrb"), std::string::npos) << r.out;
}

}  // namespace
}  // namespace hbrb::testing
