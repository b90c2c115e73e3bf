// Word repeatability on homography sequences: the homography files, the
// sequence folders, the correspondence rule, and hbrb_eval --homographies on
// sequences warped at test time from a real image.
#include "hbrb/eval/homography_eval.h"

#include <gtest/gtest.h>
#include <sys/wait.h>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <functional>
#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#include "hbrb/io/io.h"
#include "test_support.h"

namespace hbrb {
namespace {

namespace fs = std::filesystem;
using testing::ErrorCodeOf;

constexpr Homography kIdentity = {1, 0, 0, 0, 1, 0, 0, 0, 1};

std::string Slurp(const fs::path& path) {
  std::ifstream in(path);
  std::stringstream text;
  text << in.rdbuf();
  return text.str();
}

void WriteText(const fs::path& path, const std::string& text) {
  std::ofstream out(path, std::ios::binary);
  out << text;
  ASSERT_TRUE(out.good()) << path;
}

std::string HomographyText(const Homography& h) {
  std::string text;
  char number[40];
  for (int i = 0; i < 9; ++i) {
    std::snprintf(number, sizeof(number), "%.17g", h[static_cast<std::size_t>(i)]);
    text += number;
    text += i % 3 == 2 ? "\n" : "   ";
  }
  return text;
}

// A homography about the image centre: rotation, scale, a shift and
// projective terms.
Homography ViewChange(double degrees, double scale, double px, double py, double tx, double ty,
                      int width, int height) {
  const double a = degrees * std::acos(-1.0) / 180.0;
  const double cx = width / 2.0, cy = height / 2.0;
  const cv::Matx33d to_centre(1, 0, -cx, 0, 1, -cy, 0, 0, 1);
  const cv::Matx33d back(1, 0, cx + tx, 0, 1, cy + ty, 0, 0, 1);
  const cv::Matx33d similarity(scale * std::cos(a), -scale * std::sin(a), 0, scale * std::sin(a),
                               scale * std::cos(a), 0, 0, 0, 1);
  const cv::Matx33d projective(1, 0, 0, 0, 1, 0, px, py, 1);
  const cv::Matx33d h = back * projective * similarity * to_centre;
  Homography out;
  for (int i = 0; i < 9; ++i) out[static_cast<std::size_t>(i)] = h.val[i] / h.val[8];
  return out;
}

// Writes a grey image as a colour PPM (the sequences' format).
bool WritePpm(const fs::path& path, const cv::Mat& gray) {
  cv::Mat bgr;
  cv::cvtColor(gray, bgr, cv::COLOR_GRAY2BGR);
  return cv::imwrite(path.string(), bgr);
}

enum class Naming { kHpatches, kOxford };

// Writes a sequence: image 1 is `gray`, image k its warp by homographies[k-2],
// as PPM files with HPatches (1.ppm, H_1_k) or Oxford (img1.ppm, H1tokp) names.
void WriteSequence(const fs::path& folder, const cv::Mat& gray,
                   const std::vector<Homography>& homographies, Naming naming) {
  fs::create_directories(folder);
  const std::string prefix = naming == Naming::kOxford ? "img" : "";
  ASSERT_TRUE(WritePpm(folder / (prefix + "1.ppm"), gray));
  for (std::size_t v = 0; v < homographies.size(); ++v) {
    const int k = static_cast<int>(v) + 2;
    cv::Mat h(3, 3, CV_64F);
    for (int i = 0; i < 9; ++i)
      h.at<double>(i / 3, i % 3) = homographies[v][static_cast<std::size_t>(i)];
    cv::Mat warped;
    cv::warpPerspective(gray, warped, h, gray.size(), cv::INTER_LINEAR, cv::BORDER_CONSTANT,
                        cv::Scalar(0));
    ASSERT_TRUE(WritePpm(folder / (prefix + std::to_string(k) + ".ppm"), warped));
    const std::string name =
        naming == Naming::kOxford ? "H1to" + std::to_string(k) + "p" : "H_1_" + std::to_string(k);
    WriteText(folder / name, HomographyText(homographies[v]));
  }
}

// The first image of the shared BSDS500 training images, grey.
cv::Mat SourceImage(const fs::path& folder) {
  const std::vector<std::string> images = ListImages({folder.string()});
  return cv::imread(images.front(), cv::IMREAD_GRAYSCALE);
}

std::vector<Homography> FiveViewChanges(const cv::Mat& gray) {
  const int w = gray.cols, h = gray.rows;
  return {ViewChange(8, 1.0, 0, 0, 4, -3, w, h), ViewChange(0, 1.15, 0.00012, 0, 0, 0, w, h),
          ViewChange(-12, 0.9, 0, 0.0002, -5, 6, w, h),
          ViewChange(18, 1.1, 0.0002, -0.0001, 0, 0, w, h),
          ViewChange(-25, 0.85, -0.00025, 0.0002, 8, 2, w, h)};
}

int RunEval(const std::string& arguments, const fs::path& out, const fs::path& err) {
  const std::string command =
      std::string(HBRB_EVAL_PATH) + " " + arguments + " >" + out.string() + " 2>" + err.string();
  const int status = std::system(command.c_str());
  return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
}

Keypoint At(float x, float y, float size) {
  Keypoint k;
  k.x = x;
  k.y = y;
  k.size = size;
  return k;
}

TEST(HomographyFile, ParsesNineNumbersStrictly) {
  const Homography h = ParseHomography(" 1 0 +2.5\n0\t1e0 -3\n1e-5 0 1\n", "h");
  EXPECT_EQ(h, (Homography{1, 0, 2.5, 0, 1, -3, 1e-5, 0, 1}));
  std::string message;
  EXPECT_EQ(ErrorCodeOf([] { ParseHomography("1 0 0 0 1 0 0 0", "H_1_2"); }, &message),
            ErrorCode::kCorrupt);
  EXPECT_NE(message.find("H_1_2: 8 numbers, expected 9"), std::string::npos) << message;
  EXPECT_EQ(ErrorCodeOf([] { ParseHomography("1 0 0 0 1 0 0 0 1 0", "f"); }, &message),
            ErrorCode::kCorrupt);
  EXPECT_NE(message.find("more than 9"), std::string::npos) << message;
  EXPECT_EQ(ErrorCodeOf([] { ParseHomography("1 0 0\n0 1 0,\n0 0 1", "f"); }, &message),
            ErrorCode::kCorrupt);
  EXPECT_NE(message.find("f: line 2: '0,' is not a finite number"), std::string::npos) << message;
  EXPECT_EQ(ErrorCodeOf([] { ParseHomography(std::string("1 0 0 0 1 0 0 0 1\0\x01", 19), "f"); },
                        &message),
            ErrorCode::kCorrupt);
  EXPECT_NE(message.find("f: line 1: '1?\?' is not a finite number"), std::string::npos) << message;
  for (const char* bad : {"1 0 0 0 1 0 0 0 nan", "1 0 0 0 1 0 0 0 inf", "1 0 0 0 1 0 0 0 1e999",
                          "1 0 0 0 1 0 0 0 0x1", "1 0 0 0 1 0 0 0 --1", "1 0 0 0 1 0 0 0 +"}) {
    EXPECT_EQ(ErrorCodeOf([&] { ParseHomography(bad, "f"); }), ErrorCode::kCorrupt) << bad;
  }
  // Singular: rank 2 and rank 0.
  EXPECT_EQ(ErrorCodeOf([] { ParseHomography("1 2 3 2 4 6 0 0 1", "H_1_3"); }, &message),
            ErrorCode::kCorrupt);
  EXPECT_NE(message.find("H_1_3: singular"), std::string::npos) << message;
  EXPECT_EQ(ErrorCodeOf([] { ParseHomography("0 0 0 0 0 0 0 0 0", "f"); }), ErrorCode::kCorrupt);
  // A tiny but regular matrix is a homography (scale does not matter).
  EXPECT_NO_THROW(ParseHomography("1e-9 0 0 0 1e-9 0 0 0 1e-9", "f"));
}

// Mutated homography files (bytes replaced, inserted, cut) parse to a
// regular matrix or are refused as corrupt, never anything else.
TEST(HomographyFile, MutatedTextIsParsedOrRefused) {
  const std::string valid = HomographyText({0.9, -0.1, 12.5, 0.05, 1.1, -7.25, 1e-5, -2e-5, 1});
  constexpr char kBytes[] = "0123456789+-.eE \t\n\r,xinfa\0\xff";
  const std::string alphabet(kBytes, sizeof(kBytes) - 1);  // With the NUL byte.
  std::mt19937 rng(7);
  std::size_t parsed = 0;
  for (int round = 0; round < 20000; ++round) {
    std::string text = valid;
    const int edits = 1 + static_cast<int>(rng() % 4);
    for (int e = 0; e < edits && !text.empty(); ++e) {
      const std::size_t at = rng() % text.size();
      const char c = alphabet[rng() % alphabet.size()];
      switch (rng() % 3) {
        case 0:
          text[at] = c;
          break;
        case 1:
          text.insert(text.begin() + static_cast<std::ptrdiff_t>(at), c);
          break;
        default:
          text.erase(at, 1 + rng() % 8);
          break;
      }
    }
    try {
      const Homography h = ParseHomography(text, "mutated");
      for (const double v : h) ASSERT_TRUE(std::isfinite(v)) << text;
      ++parsed;
    } catch (const Error& e) {
      ASSERT_EQ(e.code(), ErrorCode::kCorrupt) << text;
      ASSERT_EQ(std::string(e.what()).rfind("mutated: ", 0), 0u) << e.what();
    }
  }
  EXPECT_GT(parsed, 100u);  // Some mutations keep nine numbers.
}

TEST(HomographyFile, ReadRefusesMissingAndOversizedFiles) {
  testing::TempDir dir;
  std::string message;
  EXPECT_EQ(ErrorCodeOf([&] { ReadHomography((dir.path() / "H_1_2").string()); }, &message),
            ErrorCode::kNotFound);
  EXPECT_NE(message.find("H_1_2"), std::string::npos) << message;
  // Nine numbers after 64 KiB of blanks: refused for its size, unread.
  WriteText(dir.path() / "big",
            std::string(kMaxHomographyFileBytes, ' ') + HomographyText(kIdentity));
  EXPECT_EQ(ErrorCodeOf([&] { ReadHomography((dir.path() / "big").string()); }, &message),
            ErrorCode::kResourceExhausted);
  EXPECT_NE(message.find("big: larger than"), std::string::npos) << message;
  WriteText(dir.path() / "ok", HomographyText({2, 0, 1, 0, 2, 1, 0, 0, 1}));
  EXPECT_EQ(ReadHomography((dir.path() / "ok").string()), (Homography{2, 0, 1, 0, 2, 1, 0, 0, 1}));
}

TEST(HomographyMapping, MapsPointsAndLocalScale) {
  double x = 0, y = 0, scale = 0;
  ASSERT_TRUE(MapPoint({2, 0, 5, 0, 2, -1, 0, 0, 1}, 3, 4, &x, &y, &scale));
  EXPECT_DOUBLE_EQ(x, 11);
  EXPECT_DOUBLE_EQ(y, 7);
  EXPECT_DOUBLE_EQ(scale, 2);
  // w = 0.001 x + 1: at x = 1000 the projective mapping halves lengths
  // along x and y (the Jacobian is diag(1/4, 1/2)) ...
  ASSERT_TRUE(MapPoint({1, 0, 0, 0, 1, 0, 0.001, 0, 1}, 1000, 0, &x, &y, &scale));
  EXPECT_DOUBLE_EQ(x, 500);
  EXPECT_NEAR(scale, std::sqrt(0.25 * 0.5), 1e-12);
  // ... and a point on the line at infinity has no image.
  EXPECT_FALSE(MapPoint({1, 0, 0, 0, 1, 0, 0.001, 0, 1}, -1000, 0, &x, &y));
}

TEST(HomographyMatcher, MutualNearestWithinRadiusAndScale) {
  HomographyEvalOptions options;
  options.match_radius = 2.5;
  options.max_scale_ratio = 1.5;
  // Image k is image 1 scaled by 2: a keypoint of size s at (x, y) should
  // appear with size 2 s at (2x, 2y).
  const Homography twice = {2, 0, 0, 0, 2, 0, 0, 0, 1};
  const std::vector<Keypoint> a = {
      At(10, 10, 31),  // 0: b0 at 1 px, right size.
      At(30, 10, 31),  // 1: b1 at 3 px, outside the radius.
      At(50, 10, 31),  // 2: b2 at the right place but the same size (ratio 0.5).
      At(70, 10, 31),  // 3: b3 at 2 px, b4 at 1 px but 1.6 times too big: b3.
      At(90, 10, 31),  // 4 and 5 both map near b5; 5 is nearer, so 4 has no partner.
      At(90.6f, 10, 31), At(500, 10, 31),  // 6: maps outside the 400 x 100 image.
  };
  const std::vector<Keypoint> b = {
      At(21, 20, 62),   At(63, 20, 62),  At(100, 20, 31),  At(142, 20, 62),
      At(141, 20, 100), At(181, 20, 62), At(1000, 20, 62),
  };
  const auto pairs = MatchUnderHomography(a, b, twice, 400, 100, options);
  const std::vector<std::pair<std::uint32_t, std::uint32_t>> expected = {{0, 0}, {3, 3}, {5, 5}};
  EXPECT_EQ(pairs, expected);

  // A looser scale rule accepts b2 for a2 and, b4 being nearer, b4 for a3.
  options.max_scale_ratio = 2.0;
  const auto loose = MatchUnderHomography(a, b, twice, 400, 100, options);
  const std::vector<std::pair<std::uint32_t, std::uint32_t>> loose_expected = {
      {0, 0}, {2, 2}, {3, 4}, {5, 5}};
  EXPECT_EQ(loose, loose_expected);

  // By default the scale rule follows the pyramid: 1.25 x the ORB scale
  // factor, 1.5 at 1.2 (the strict pairs above), 2 at 1.6 (the loose ones).
  HomographyEvalOptions following;
  EXPECT_EQ(following.max_scale_ratio, 0);
  EXPECT_NEAR(following.ScaleRatio(), 1.5, 1e-6);  // scale_factor is a float.
  EXPECT_EQ(MatchUnderHomography(a, b, twice, 400, 100, following), expected);
  following.orb.scale_factor = 1.6f;
  EXPECT_NEAR(following.ScaleRatio(), 2.0, 1e-6);
  following.orb.scale_factor = 1.61f;  // Just past 2, so the ratio 0.5 of a2 and b2 passes.
  EXPECT_EQ(MatchUnderHomography(a, b, twice, 400, 100, following), loose_expected);
  following.max_scale_ratio = 1.5;  // A ratio given is kept, whatever the pyramid.
  EXPECT_EQ(following.ScaleRatio(), 1.5);
  EXPECT_EQ(MatchUnderHomography(a, b, twice, 400, 100, following), expected);

  // A larger radius reaches b1 for a1.
  options.max_scale_ratio = 1.5;
  options.match_radius = 3.5;
  const auto wide = MatchUnderHomography(a, b, twice, 400, 100, options);
  EXPECT_NE(std::find(wide.begin(), wide.end(), std::make_pair(1u, 1u)), wide.end());
  // Options out of range are refused by name.
  for (const auto& [field, set] :
       std::vector<std::pair<std::string, std::function<void(HomographyEvalOptions&)>>>{
           {"match_radius", [](HomographyEvalOptions& o) { o.match_radius = 0.05; }},
           {"match_radius", [](HomographyEvalOptions& o) { o.match_radius = NAN; }},
           {"max_scale_ratio", [](HomographyEvalOptions& o) { o.max_scale_ratio = 0.9; }},
           {"random_pairs", [](HomographyEvalOptions& o) { o.random_pairs = 0; }}}) {
    HomographyEvalOptions bad;
    set(bad);
    std::string message;
    EXPECT_EQ(ErrorCodeOf([&] { bad.Check(); }, &message), ErrorCode::kInvalidArgument) << field;
    EXPECT_EQ(message.rfind(field, 0), 0u) << message;
  }
  EXPECT_NO_THROW(HomographyEvalOptions().Check());
  // Equidistant candidates go to the lower index, both ways.
  const std::vector<Keypoint> c = {At(10, 10, 31)};
  const std::vector<Keypoint> d = {At(11, 10, 31), At(9, 10, 31)};
  options.match_radius = 2.5;
  const auto tie = MatchUnderHomography(c, d, kIdentity, 100, 100, options);
  ASSERT_EQ(tie.size(), 1u);
  EXPECT_EQ(tie[0].second, 0u);
}

TEST(HomographySequenceFolder, FindsImagesAndHomographies) {
  testing::TempDir dir;
  const cv::Mat gray(60, 80, CV_8UC1, cv::Scalar(100));
  WriteSequence(dir.path() / "hp", gray, {kIdentity, {1, 0, 3, 0, 1, 0, 0, 0, 1}},
                Naming::kHpatches);
  const HomographySequence hp = ReadHomographySequence((dir.path() / "hp").string());
  EXPECT_EQ(hp.name, "hp");
  EXPECT_EQ(fs::path(hp.reference).filename(), "1.ppm");
  ASSERT_EQ(hp.views.size(), 2u);
  EXPECT_EQ(hp.views[1].index, 3);
  EXPECT_EQ(fs::path(hp.views[1].homography_file).filename(), "H_1_3");
  EXPECT_EQ(hp.views[1].h[2], 3);
  // Oxford names; a trailing slash names the same sequence.
  WriteSequence(dir.path() / "ox", gray, {kIdentity}, Naming::kOxford);
  const HomographySequence ox = ReadHomographySequence((dir.path() / "ox").string() + "/");
  EXPECT_EQ(ox.name, "ox");
  ASSERT_EQ(ox.views.size(), 1u);
  EXPECT_EQ(fs::path(ox.views[0].homography_file).filename(), "H1to2p");

  std::string message;
  EXPECT_EQ(ErrorCodeOf([&] { ReadHomographySequence((dir.path() / "none").string()); }, &message),
            ErrorCode::kNotFound);
  EXPECT_NE(message.find("none: no such sequence folder"), std::string::npos) << message;
  // Two images numbered 2.
  ASSERT_TRUE(WritePpm(dir.path() / "hp" / "2.png", gray));
  EXPECT_EQ(ErrorCodeOf([&] { ReadHomographySequence((dir.path() / "hp").string()); }, &message),
            ErrorCode::kInvalidArgument);
  EXPECT_NE(message.find("two images numbered 2"), std::string::npos) << message;
  // No image 1.
  fs::create_directories(dir.path() / "no1");
  ASSERT_TRUE(WritePpm(dir.path() / "no1" / "2.ppm", gray));
  ASSERT_TRUE(WritePpm(dir.path() / "no1" / "3.ppm", gray));
  EXPECT_EQ(ErrorCodeOf([&] { ReadHomographySequence((dir.path() / "no1").string()); }, &message),
            ErrorCode::kNotFound);
  EXPECT_NE(message.find("no image 1"), std::string::npos) << message;
}

// Extraction and evaluation of a sequence of identical images.
TEST(HomographyEval, IdentityGivesFullRepeatabilityAtEveryLevel) {
  HBRB_REQUIRE_DATA(folder, "train/bsds500");
  HBRB_REQUIRE_DATA(vocabulary_path, "interop/dbow2-k9L3/small_voc.yml.gz");
  testing::TempDir dir;
  const cv::Mat gray = SourceImage(folder);
  ASSERT_FALSE(gray.empty());
  WriteSequence(dir.path() / "same", gray, std::vector<Homography>(5, kIdentity),
                Naming::kHpatches);
  HomographyEvalOptions options;
  options.random_pairs = 10000;
  options.threads = 2;
  const auto sets =
      PrepareHomographySets({ReadHomographySequence((dir.path() / "same").string())}, options);
  ASSERT_EQ(sets.size(), 1u);
  ASSERT_EQ(sets[0].views.size(), 5u);
  const VocabularyPtr vocabulary = LoadVocabulary(vocabulary_path.string()).vocabulary;
  const HomographyEvalResult result = EvaluateHomographies(*vocabulary, sets);
  EXPECT_EQ(result.L, 3);
  const WordAgreement& total = result.total;
  EXPECT_GT(total.true_pairs, 5 * 300u);
  EXPECT_EQ(total.random_pairs, 5 * 2000u);
  ASSERT_EQ(total.levels, 3);
  for (int level = 0; level < 3; ++level) {
    EXPECT_EQ(total.repeatability(level), 1.0) << "level " << level;
    EXPECT_LT(*total.collision(level), 0.5) << "level " << level;
  }
  EXPECT_FALSE(total.repeatability(3).has_value());
  for (const HomographyViewResult& view : result.sequences[0].views) {
    EXPECT_EQ(view.keypoints, result.sequences[0].reference_keypoints);
  }
}

// hbrb_eval --homographies on a real image warped by five known homographies,
// once named as HPatches and once as the Oxford set: the same figures, true
// pairs agreeing far more often than random ones, more the higher the level.
TEST(HomographyEvalTool, WarpedSequenceInBothLayouts) {
  HBRB_REQUIRE_DATA(folder, "train/bsds500");
  HBRB_REQUIRE_DATA(small, "interop/dbow2-k9L3/small_voc.yml.gz");
  HBRB_REQUIRE_DATA(large, "interop/dbow3-k10L5/vocabulary.yml.gz");
  testing::TempDir dir;
  const cv::Mat gray = SourceImage(folder);
  ASSERT_FALSE(gray.empty());
  const std::vector<Homography> views = FiveViewChanges(gray);
  WriteSequence(dir.path() / "hp_scene", gray, views, Naming::kHpatches);
  WriteSequence(dir.path() / "ox_scene", gray, views, Naming::kOxford);
  const std::string common = "--vocab " + small.string() + " " + large.string() +
                             " --threads 2 --random-pairs 20000 --json";
  const fs::path out = dir.path() / "out.json";
  const fs::path err = dir.path() / "err.txt";
  ASSERT_EQ(RunEval(common + " --homographies " + (dir.path() / "hp_scene").string() + " --csv " +
                        (dir.path() / "hp.csv").string(),
                    out, err),
            0)
      << Slurp(err);
  const nlohmann::json hp = nlohmann::json::parse(Slurp(out));
  ASSERT_EQ(RunEval(common + " --homographies " + (dir.path() / "ox_scene").string() + " --csv " +
                        (dir.path() / "ox.csv").string(),
                    out, err),
            0)
      << Slurp(err);
  const nlohmann::json ox = nlohmann::json::parse(Slurp(out));
  EXPECT_EQ(hp["match_radius"], 2.5);
  ASSERT_EQ(hp["vocabularies"].size(), 2u);
  for (std::size_t v = 0; v < 2; ++v) {
    const nlohmann::json& vocabulary = hp["vocabularies"][v];
    SCOPED_TRACE(vocabulary["vocabulary"].get<std::string>());
    ASSERT_EQ(vocabulary["sequences"].size(), 1u);
    const nlohmann::json& sequence = vocabulary["sequences"][0];
    EXPECT_EQ(sequence["sequence"], "hp_scene");
    EXPECT_EQ(ox["vocabularies"][v]["sequences"][0]["sequence"], "ox_scene");
    ASSERT_EQ(sequence["images"].size(), 5u);
    // The layouts differ in names only.
    EXPECT_EQ(sequence["images"], ox["vocabularies"][v]["sequences"][0]["images"]);
    EXPECT_EQ(vocabulary["overall"], ox["vocabularies"][v]["overall"]);
    for (const nlohmann::json& image : sequence["images"]) {
      EXPECT_GT(image["true_pairs"].get<int>(), 100) << image.dump();
      EXPECT_EQ(image["random_pairs"].get<int>(), 4000);
    }
    const nlohmann::json& levels = vocabulary["overall"]["levels"];
    ASSERT_EQ(levels.size(), 3u);
    const int L = vocabulary["L"].get<int>();
    double previous = 0;
    for (int level = 0; level < 3; ++level) {
      EXPECT_EQ(levels[level]["levels_up"], level);
      EXPECT_EQ(levels[level]["depth"], L - level);
      const double repeatability = levels[level]["repeatability"].get<double>();
      const double collision = levels[level]["collision"].get<double>();
      EXPECT_GE(repeatability, previous) << "level " << level;
      EXPECT_LT(repeatability, 1.0) << "level " << level;
      // Far above chance: ten times at the words, twice two levels up
      // (where a k = 9 tree has only 9 nodes).
      EXPECT_GT(repeatability, (level == 0 ? 10 : 2) * collision) << "level " << level;
      previous = repeatability;
    }
    // Pooled over the views: the counts add up.
    int true_pairs = 0;
    for (const nlohmann::json& image : sequence["images"])
      true_pairs += image["true_pairs"].get<int>();
    EXPECT_EQ(vocabulary["overall"]["true_pairs"], true_pairs);
  }
  // The CSV holds the same counts.
  const std::string csv = Slurp(dir.path() / "hp.csv");
  const nlohmann::json& first = hp["vocabularies"][0];
  const std::string overall_leaves =
      first["vocabulary"].get<std::string>() + ",overall,all,0," +
      std::to_string(first["L"].get<int>()) + "," +
      std::to_string(first["overall"]["true_pairs"].get<int>()) + "," +
      std::to_string(first["overall"]["levels"][0]["same_true"].get<int>()) + ",";
  EXPECT_NE(csv.find(overall_leaves), std::string::npos) << csv;

  // The markdown table: one per vocabulary, a row per image pair, the sequence and overall.
  ASSERT_EQ(
      RunEval("--vocab " + small.string() + " --threads 2 --homographies " +
                  (dir.path() / "hp_scene").string() + " --csv " + (dir.path() / "t.csv").string(),
              out, err),
      0)
      << Slurp(err);
  const std::string table = Slurp(out);
  EXPECT_NE(table.find("## small_voc.yml.gz (L 3, "), std::string::npos) << table;
  // The ORB flags reach the extraction.
  ASSERT_EQ(
      RunEval("--vocab " + small.string() + " --threads 2 --features 150 --json --homographies " +
                  (dir.path() / "hp_scene").string() + " --csv " + (dir.path() / "f.csv").string(),
              out, err),
      0)
      << Slurp(err);
  const nlohmann::json few = nlohmann::json::parse(Slurp(out))["vocabularies"][0]["sequences"][0];
  EXPECT_LE(few["reference_keypoints"].get<int>(), 150);
  EXPECT_GT(few["reference_keypoints"].get<int>(), 100);
  for (const nlohmann::json& image : few["images"]) EXPECT_LE(image["keypoints"].get<int>(), 150);
  EXPECT_NE(table.find("| leaves rep | leaves coll | L-1 rep | L-1 coll | L-2 rep | L-2 coll |"),
            std::string::npos)
      << table;
  EXPECT_NE(table.find("| hp_scene | 1-6 |"), std::string::npos) << table;
  EXPECT_NE(table.find("| hp_scene | all |"), std::string::npos) << table;
  EXPECT_NE(table.find("| overall | all |"), std::string::npos) << table;
}

// Every sequence problem is reported, naming the file, before any extraction.
TEST(HomographyEvalTool, ReportsBadSequencesBeforeAnyWork) {
  HBRB_REQUIRE_DATA(small, "interop/dbow2-k9L3/small_voc.yml.gz");
  testing::TempDir dir;
  const cv::Mat gray(120, 160, CV_8UC1, cv::Scalar(90));
  const std::vector<Homography> two = {kIdentity, kIdentity};
  const fs::path out = dir.path() / "out.txt";
  const fs::path err = dir.path() / "err.txt";
  const std::string vocab =
      "--vocab " + small.string() + " --csv " + (dir.path() / "e.csv").string();
  auto expect_error = [&](const fs::path& sequence, const std::string& needle) {
    EXPECT_EQ(RunEval(vocab + " --homographies " + (dir.path() / "fine").string() + " " +
                          sequence.string(),
                      out, err),
              1)
        << needle;
    const std::string text = Slurp(err);
    EXPECT_NE(text.find(needle), std::string::npos) << text;
    EXPECT_EQ(text.find("extracting"), std::string::npos) << text;
  };
  WriteSequence(dir.path() / "fine", gray, two, Naming::kHpatches);

  WriteSequence(dir.path() / "missing_h", gray, two, Naming::kHpatches);
  fs::remove(dir.path() / "missing_h" / "H_1_3");
  expect_error(dir.path() / "missing_h", (dir.path() / "missing_h" / "H_1_3").string() +
                                             ": missing (nor is there " +
                                             (dir.path() / "missing_h" / "H1to3p").string());

  WriteSequence(dir.path() / "singular", gray, two, Naming::kOxford);
  WriteText(dir.path() / "singular" / "H1to2p", "1 0 0\n1 0 0\n0 0 1\n");
  expect_error(dir.path() / "singular",
               (dir.path() / "singular" / "H1to2p").string() + ": singular homography");

  WriteSequence(dir.path() / "short", gray, two, Naming::kHpatches);
  WriteText(dir.path() / "short" / "H_1_2", "1 0 0\n0 1 0\n");
  expect_error(dir.path() / "short",
               (dir.path() / "short" / "H_1_2").string() + ": 6 numbers, expected 9");

  fs::create_directories(dir.path() / "one");
  ASSERT_TRUE(WritePpm(dir.path() / "one" / "1.ppm", gray));
  expect_error(dir.path() / "one", (dir.path() / "one").string() +
                                       ": 1 numbered image(s) found, a sequence needs at least 2");

  fs::create_directories(dir.path() / "empty");
  expect_error(dir.path() / "empty", (dir.path() / "empty").string() + ": 0 numbered image(s)");
  expect_error(dir.path() / "absent",
               (dir.path() / "absent").string() + ": no such sequence folder");
  expect_error(dir.path() / "fine" / "1.ppm", "not a folder");

  // The command line itself.
  EXPECT_EQ(RunEval(vocab, out, err), 2);
  EXPECT_NE(Slurp(err).find("give either --images or --homographies"), std::string::npos)
      << Slurp(err);
  EXPECT_EQ(RunEval(vocab + " --images " + (dir.path() / "fine").string() + " --homographies " +
                        (dir.path() / "fine").string(),
                    out, err),
            2);
  EXPECT_EQ(
      RunEval(vocab + " --limit 3 --homographies " + (dir.path() / "fine").string(), out, err), 2);
  EXPECT_NE(Slurp(err).find("--limit apply to --images"), std::string::npos) << Slurp(err);
  for (const char* bad :
       {"--match-radius 0", "--match-radius -1", "--max-scale-ratio 0.5", "--match-radius nan"}) {
    EXPECT_EQ(
        RunEval(vocab + " " + bad + " --homographies " + (dir.path() / "fine").string(), out, err),
        2)
        << bad;
    // The flag is named, as the user wrote it.
    const std::string flag = std::string(bad).substr(0, std::string(bad).find(' '));
    EXPECT_NE(Slurp(err).find(flag), std::string::npos) << bad << ": " << Slurp(err);
  }
  for (const char* good : {"--max-scale-ratio 0", "--max-scale-ratio 1", "--max-scale-ratio 100"}) {
    RunEval(vocab + " " + good + " --homographies " + (dir.path() / "absent").string(), out, err);
    EXPECT_EQ(Slurp(err).find("--max-scale-ratio"), std::string::npos)
        << good << ": " << Slurp(err);
  }
  // A vocabulary that cannot be read is found before the extraction too.
  EXPECT_EQ(RunEval("--vocab " + (dir.path() / "absent.bin").string() + " --homographies " +
                        (dir.path() / "fine").string(),
                    out, err),
            1);
  EXPECT_NE(Slurp(err).find("absent.bin"), std::string::npos) << Slurp(err);
  EXPECT_EQ(Slurp(err).find("extracting"), std::string::npos) << Slurp(err);
}

}  // namespace
}  // namespace hbrb
