// hbrb_loop_eval and `hbrb_eval loops` end to end on the shared data: the
// table, the CSV files and the PR-curve pictures.
#include <gtest/gtest.h>
#include <sys/wait.h>

#include <array>
#include <chrono>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <sstream>
#include <string>

#include "hbrb/eval/loop_eval.h"
#include "test_support.h"

namespace hbrb {
namespace {

namespace fs = std::filesystem;

std::string Slurp(const fs::path& path) {
  std::ifstream in(path);
  std::stringstream text;
  text << in.rdbuf();
  return text.str();
}

int RunCommand(const std::string& command_line, const fs::path& out, const fs::path& err) {
  const std::string command = command_line + " >" + out.string() + " 2>" + err.string();
  const int status = std::system(command.c_str());
  return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
}

// Pixels of exactly palette colour `color` in `image`, within the box of
// half-size `radius` around `at` (the whole image when radius < 0).
int CountPaletteColor(const cv::Mat& image, int color, std::array<int, 2> at = {0, 0},
                      int radius = -1) {
  const std::array<std::uint8_t, 3> bgr = PrCurveColor(color);
  int count = 0;
  for (int y = 0; y < image.rows; ++y) {
    for (int x = 0; x < image.cols; ++x) {
      if (radius >= 0 && (std::abs(x - at[0]) > radius || std::abs(y - at[1]) > radius)) continue;
      const cv::Vec3b p = image.at<cv::Vec3b>(y, x);
      count += p[0] == bgr[0] && p[1] == bgr[1] && p[2] == bgr[2];
    }
  }
  return count;
}

// The curves of a NAME_rtabmap_pr.csv file, as the tool draws them.
std::vector<NamedCurve> CurvesOfCsv(const std::string& csv, int color) {
  std::vector<NamedCurve> curves = {{"detector", {}, color}, {"top1", {}, color, true}};
  std::istringstream lines(csv);
  std::string line;
  std::getline(lines, line);  // Header.
  while (std::getline(lines, line)) {
    std::istringstream fields(line);
    std::string curve, threshold, predictions, true_positives, precision, recall;
    std::getline(fields, curve, ',');
    std::getline(fields, threshold, ',');
    std::getline(fields, predictions, ',');
    std::getline(fields, true_positives, ',');
    std::getline(fields, precision, ',');
    std::getline(fields, recall);
    curves[curve == "detector" ? 0 : 1].points.push_back(
        {std::stod(threshold), std::stoul(predictions), std::stoul(true_positives),
         std::stod(precision), std::stod(recall)});
  }
  return curves;
}

// The value of a "vocabulary,dataset,metric,value" line of loop_eval.csv.
double LoopEvalFigure(const std::string& csv, const std::string& prefix) {
  const std::size_t at = csv.find(prefix);
  if (at == std::string::npos) return -1;
  return std::stod(csv.substr(at + prefix.size()));
}

int RunLoopEval(const std::string& arguments, const fs::path& out, const fs::path& err) {
  return RunCommand(std::string(HBRB_LOOP_EVAL_PATH) + " " + arguments, out, err);
}

fs::path EvalToolPath() { return HBRB_EVAL_PATH; }

TEST(LoopEvalTool, WritesTableCsvAndCurves) {
  HBRB_REQUIRE_DATA(vocabulary, "interop/dbow3-k10L5/vocabulary.yml.gz");
  HBRB_REQUIRE_DATA(rtabmap, "eval/rtabmap-loops/ground_truth.bmp");
  HBRB_REQUIRE_DATA(kitti, "eval/kitti07/poses.txt");
  testing::TempDir dir;
  const fs::path results = dir.path() / "results";
  const int code =
      RunLoopEval("--vocab first=" + vocabulary.string() + " " + vocabulary.string() + " --data " +
                      testing::DataDir().string() + " -o " + results.string(),
                  dir.path() / "out.txt", dir.path() / "err.txt");
  ASSERT_EQ(code, 0) << Slurp(dir.path() / "err.txt");

  const std::string table = Slurp(dir.path() / "out.txt");
  EXPECT_NE(table.find("| first |"), std::string::npos) << table;
  EXPECT_NE(table.find("| vocabulary |"), std::string::npos) << table;
  EXPECT_NE(table.find("kitti07 recall@5"), std::string::npos) << table;

  const std::string csv = Slurp(results / "loop_eval.csv");
  EXPECT_EQ(csv.rfind("vocabulary,dataset,metric,value\n", 0), 0u) << csv;
  EXPECT_NE(csv.find("first,rtabmap,recall@100%P,"), std::string::npos) << csv;
  EXPECT_NE(csv.find("vocabulary,kitti07,recall@1,"), std::string::npos) << csv;
  // Both vocabularies are the same file: the same figures.
  const std::string curve_a = Slurp(results / "first_rtabmap_pr.csv");
  EXPECT_FALSE(curve_a.empty());
  EXPECT_EQ(curve_a, Slurp(results / "vocabulary_rtabmap_pr.csv"));
  for (const char* png : {"first_rtabmap_pr.png", "rtabmap_pr_all.png"}) {
    const cv::Mat image = cv::imread((results / png).string(), cv::IMREAD_COLOR);
    EXPECT_FALSE(image.empty()) << png;
  }
  // One colour per vocabulary in every plot of the run: palette colour 0 for
  // the first, 1 for the second, in its own plot and in the shared ones.
  const cv::Mat first = cv::imread((results / "first_rtabmap_pr.png").string(), cv::IMREAD_COLOR);
  const cv::Mat second =
      cv::imread((results / "vocabulary_rtabmap_pr.png").string(), cv::IMREAD_COLOR);
  ASSERT_FALSE(first.empty());
  ASSERT_FALSE(second.empty());
  EXPECT_GT(CountPaletteColor(first, 0), 100);
  EXPECT_EQ(CountPaletteColor(first, 1), 0);
  EXPECT_GT(CountPaletteColor(second, 1), 100);
  EXPECT_EQ(CountPaletteColor(second, 0), 0);
  for (const char* png : {"rtabmap_pr_all.png", "rtabmap_pr_detector.png", "rtabmap_pr_top1.png"}) {
    const cv::Mat image = cv::imread((results / png).string(), cv::IMREAD_COLOR);
    ASSERT_FALSE(image.empty()) << png;
    EXPECT_GT(CountPaletteColor(image, 0), 20) << png;
    EXPECT_GT(CountPaletteColor(image, 1), 20) << png;
    for (int other = 2; other < 10; ++other) {
      EXPECT_EQ(CountPaletteColor(image, other), 0) << png << ", palette colour " << other;
    }
  }
  // The first vocabulary's operating point (the table's precision and
  // recall): a diamond of its colour where the layout puts that point.
  std::vector<NamedCurve> curves = CurvesOfCsv(curve_a, 0);
  const double precision = LoopEvalFigure(csv, "first,rtabmap,precision,");
  const double recall = LoopEvalFigure(csv, "first,rtabmap,recall,");
  ASSERT_GE(precision, 0) << csv;
  ASSERT_GE(recall, 0) << csv;
  curves[0].operating_point = PrPoint{0.3, 0, 0, precision, recall};
  const std::array<int, 2> at = PrCurveLayout(curves).Pixel(recall, precision);
  EXPECT_GT(CountPaletteColor(first, 0, at, 5), recall > 0 ? 70 : 35)
      << "operating point at pixel " << at[0] << "," << at[1];
}

TEST(LoopEvalTool, ReportsUsageAndMissingData) {
  testing::TempDir dir;
  EXPECT_EQ(RunLoopEval("", dir.path() / "out.txt", dir.path() / "err.txt"), 2);
  EXPECT_NE(Slurp(dir.path() / "err.txt").find("--vocab"), std::string::npos);
  EXPECT_EQ(RunLoopEval("--vocab x.bin --data " + (dir.path() / "nothing").string() + " -o " +
                            (dir.path() / "o").string(),
                        dir.path() / "out.txt", dir.path() / "err.txt"),
            1);
  EXPECT_NE(Slurp(dir.path() / "err.txt").find("nothing"), std::string::npos)
      << Slurp(dir.path() / "err.txt");
}

TEST(LoopEvalTool, EvalLoopsSubcommandGivesTheSameResults) {
  HBRB_REQUIRE_DATA(vocabulary, "interop/dbow2-k9L3/small_voc.yml.gz");
  HBRB_REQUIRE_DATA(rtabmap, "eval/rtabmap-loops/ground_truth.bmp");
  HBRB_REQUIRE_DATA(kitti, "eval/kitti07/poses.txt");
  const fs::path eval_tool = EvalToolPath();
  ASSERT_TRUE(fs::exists(eval_tool)) << eval_tool << " is not built";
  testing::TempDir dir;
  const std::string arguments = "--vocab small=" + vocabulary.string() + " --data " +
                                testing::DataDir().string() + " --features 500 -o ";
  // The first run prints the table as JSON.
  ASSERT_EQ(RunLoopEval(arguments + (dir.path() / "alias").string() + " --json",
                        dir.path() / "alias.txt", dir.path() / "alias_err.txt"),
            0)
      << Slurp(dir.path() / "alias_err.txt");
  ASSERT_EQ(RunCommand(eval_tool.string() + " loops " + arguments + (dir.path() / "loops").string(),
                       dir.path() / "loops.txt", dir.path() / "loops_err.txt"),
            0)
      << Slurp(dir.path() / "loops_err.txt");

  const std::string table = Slurp(dir.path() / "loops.txt");
  EXPECT_NE(table.find("| small |"), std::string::npos) << table;
  // Every figure of the CSV is in the JSON document, under its dataset and metric.
  const nlohmann::json document = nlohmann::json::parse(Slurp(dir.path() / "alias.txt"));
  ASSERT_EQ(document["vocabularies"].size(), 1u);
  EXPECT_EQ(document["vocabularies"][0]["vocabulary"], "small");
  const nlohmann::json& datasets = document["vocabularies"][0]["datasets"];
  std::istringstream rows(Slurp(dir.path() / "loops" / "loop_eval.csv"));
  std::string line;
  std::getline(rows, line);  // Header.
  std::size_t figure_count = 0;
  while (std::getline(rows, line)) {
    std::istringstream fields(line);
    std::string name, dataset, metric, value;
    std::getline(fields, name, ',');
    std::getline(fields, dataset, ',');
    std::getline(fields, metric, ',');
    std::getline(fields, value);
    ASSERT_TRUE(datasets.contains(dataset) && datasets[dataset].contains(metric)) << line;
    const double expected = std::stod(value);
    EXPECT_NEAR(datasets[dataset][metric].get<double>(), expected, 1e-5 * std::abs(expected))
        << line;
    ++figure_count;
  }
  EXPECT_EQ(figure_count, 7u);
  EXPECT_EQ(datasets["rtabmap"].size() + datasets["kitti07"].size(), figure_count);
  for (const char* csv : {"loop_eval.csv", "small_rtabmap_pr.csv"}) {
    const std::string figures = Slurp(dir.path() / "loops" / csv);
    EXPECT_FALSE(figures.empty()) << csv;
    EXPECT_EQ(figures, Slurp(dir.path() / "alias" / csv)) << csv;
  }
  EXPECT_FALSE(cv::imread((dir.path() / "loops" / "rtabmap_pr_all.png").string()).empty());
}

TEST(LoopEvalTool, EvalLoopsSubcommandReportsUsage) {
  const fs::path eval_tool = EvalToolPath();
  ASSERT_TRUE(fs::exists(eval_tool)) << eval_tool << " is not built";
  testing::TempDir dir;
  const fs::path out = dir.path() / "out.txt";
  const fs::path err = dir.path() / "err.txt";
  EXPECT_EQ(RunCommand(eval_tool.string() + " loops", out, err), 2);
  EXPECT_NE(Slurp(err).find("hbrb_eval loops: --vocab needs at least one file"), std::string::npos)
      << Slurp(err);
  EXPECT_EQ(RunCommand(eval_tool.string() + " loops --help", out, err), 0);
  EXPECT_NE(Slurp(out).find("usage: hbrb_eval loops --vocab"), std::string::npos) << Slurp(out);
  EXPECT_EQ(RunCommand(eval_tool.string() + " --help", out, err), 0);
  EXPECT_NE(Slurp(out).find("hbrb_eval loops --vocab"), std::string::npos) << Slurp(out);
}

TEST(LoopEvalTool, CommandLineIsCheckedBeforeAnyWork) {
  testing::TempDir dir;
  const fs::path out = dir.path() / "out.txt";
  const fs::path err = dir.path() / "err.txt";
  for (const std::string& program :
       {std::string(HBRB_LOOP_EVAL_PATH), EvalToolPath().string() + " loops"}) {
    EXPECT_EQ(RunCommand(program + " -h", out, err), 0) << program;
    EXPECT_NE(Slurp(out).find("--min-inliers"), std::string::npos) << Slurp(out);
    EXPECT_EQ(RunCommand(program + " --version", out, err), 0) << program;
    EXPECT_NE(Slurp(out).find(" 0."), std::string::npos) << Slurp(out);
    // A misspelt flag, with its suggestion.
    EXPECT_EQ(RunCommand(program + " --vocab x.bin --consistensy 2", out, err), 2) << program;
    EXPECT_NE(Slurp(err).find("did you mean '--consistency'"), std::string::npos) << Slurp(err);
    // Ranges and the detector's own checks.
    for (const char* bad :
         {"--threads -1", "--features 0", "--levelsup 11", "--min-inliers=0", "--consistency ten",
          "--radius -2", "--upscale 9", "--scale-factor 1", "--score brief"}) {
      EXPECT_EQ(RunCommand(program + " --vocab x.bin " + bad, out, err), 2) << bad;
    }
    // An output folder that cannot be made (under a file), before reading the data.
    const fs::path file = dir.path() / "file";
    std::ofstream(file) << "not a folder";
    const auto start = std::chrono::steady_clock::now();
    EXPECT_EQ(RunCommand(program + " --vocab x.bin --out=" + (file / "results").string(), out, err),
              2);
    EXPECT_NE(Slurp(err).find(file.string() + " is not a folder"), std::string::npos) << Slurp(err);
    EXPECT_LT(std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count(), 5.0);
  }
}

TEST(LoopEvalTool, EveryVocabularyIsLoadedBeforeTheExtraction) {
  HBRB_REQUIRE_DATA(vocabulary, "interop/dbow2-k9L3/small_voc.yml.gz");
  HBRB_REQUIRE_DATA(rtabmap, "eval/rtabmap-loops/ground_truth.bmp");
  HBRB_REQUIRE_DATA(kitti, "eval/kitti07/poses.txt");
  testing::TempDir dir;
  const fs::path err = dir.path() / "err.txt";
  const auto start = std::chrono::steady_clock::now();
  EXPECT_EQ(RunLoopEval(
                "--vocab " + vocabulary.string() + " " + (dir.path() / "absent.bin").string() +
                    " --data=" + testing::DataDir().string() + " -o " + (dir.path() / "o").string(),
                dir.path() / "out.txt", err),
            1);
  EXPECT_LT(std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count(), 10.0);
  EXPECT_NE(Slurp(err).find("absent.bin"), std::string::npos) << Slurp(err);
  EXPECT_EQ(Slurp(err).find("extracting"), std::string::npos) << Slurp(err);
}

}  // namespace
}  // namespace hbrb
