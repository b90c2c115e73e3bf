// hbrb_loop_eval end to end on the shared data: the table, the CSV files and
// the PR-curve pictures.
#include <gtest/gtest.h>
#include <sys/wait.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <opencv2/imgcodecs.hpp>
#include <sstream>
#include <string>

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

int RunLoopEval(const std::string& arguments, const fs::path& out, const fs::path& err) {
  const std::string command = std::string(HBRB_LOOP_EVAL_PATH) + " " + arguments + " >" +
                              out.string() + " 2>" + err.string();
  const int status = std::system(command.c_str());
  return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
}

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

}  // namespace
}  // namespace hbrb
