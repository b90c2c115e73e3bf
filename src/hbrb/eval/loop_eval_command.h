// The loop-detection evaluation command shared by `hbrb_eval loops` and
// hbrb_loop_eval: loop detection and place recognition of one or more
// vocabularies on the shared real sequences, as one comparison table.
#pragma once

#include <unistd.h>

#include <CLI/CLI.hpp>
#include <algorithm>
#include <array>
#include <charconv>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <exception>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <nlohmann/json.hpp>
#include <string>
#include <system_error>
#include <type_traits>
#include <utility>
#include <vector>

#include "hbrb/eval/loop_eval.h"
#include "hbrb/features/features.h"
#include "hbrb/features/orb_flags.h"
#include "hbrb/io/io.h"
#include "hbrb/loops/loop_detector.h"
#include "hbrb/util/cli.h"
#include "hbrb/util/error.h"
#include "hbrb/util/limits.h"

namespace hbrb::tools {

using namespace hbrb::cli;  // NOLINT: the command-line plumbing of every program.

// The usage synopsis, `program` being the command line that starts the command.
inline std::string LoopEvalSynopsis(const std::string& program) {
  return "usage: " + program + " --vocab [NAME=]FILE... [options]";
}

struct LoopEvalArgs {
  std::vector<std::string> vocabularies;  // "[NAME=]FILE" as given.
  std::string data;                       // Shared data folder.
  std::string out = "loop_eval";          // Output folder of the CSV and PNG files.
  int threads = 0;                        // Feature extraction threads, 0: all.
  OrbOptions orb;                         // Feature extraction of every frame.
  int levelsup = 2;                       // FeatureVector level of the geometric check.
  int consistency = 3;                    // Consecutive consistent queries needed.
  int min_inliers = 12;                   // RANSAC inliers needed.
  double alpha = 0.3;                     // Minimum normalised score of the operating point.
  double radius = 5;                      // Place recognition radius in metres.
  bool json = false;                      // The table as one JSON document.
};

// The loop detector's options of the command line.
inline LoopDetectorOptions LoopEvalDetectorOptions(const LoopEvalArgs& args) {
  LoopDetectorOptions detector;
  detector.geometry.levelsup = args.levelsup;
  detector.temporal_consistency = args.consistency;
  detector.geometry.min_inliers = static_cast<std::size_t>(args.min_inliers);
  detector.min_normalized_score = args.alpha;
  return detector;
}

// Fills `app` (named after the command) with the command's options.
inline void AddLoopEvalOptions(CLI::App& app, LoopEvalArgs& args) {
  app.formatter(std::make_shared<UsageFormatter>(LoopEvalSynopsis(app.get_name())));
  app.description(
      "Runs data/eval/rtabmap-loops through loop detection (precision, recall, recall at\n"
      "100% precision, raw top-1 retrieval curve) and data/eval/kitti07 as place\n"
      "recognition (even frames the map, odd frames the queries: recall@1, recall@5\n"
      "within 5 m) for every vocabulary, and prints one markdown table.");
  app.set_version_flag("--version", std::string(app.get_name()) + " " + HBRB_VERSION);
  app.add_option("--vocab", args.vocabularies,
                 "vocabulary files (any readable format), optionally named NAME=FILE\n"
                 "(default name: the file name up to its first dot)");
  app.add_option("--data", args.data, "shared data folder ($HBRB_DATA_DIR, else ../shared/data)");
  app.add_option("-o,--out", args.out, "output folder for CSV and PNG files")
      ->capture_default_str();
  AddNumber(app, "--threads", args.threads, "feature extraction threads, 0 = all", 0, 4096);
  AddOrbFlags(app, args.orb);
  AddNumber(app, "--levelsup", args.levelsup, "FeatureVector level of the geometric check", 0,
            kMaxDepth);
  AddNumber(app, "--consistency", args.consistency, "consecutive consistent queries needed", 1,
            1 << 20);
  AddNumber(app, "--min-inliers", args.min_inliers, "RANSAC inliers needed", 1, 1 << 20);
  AddReal(app, "--alpha", args.alpha, "minimum normalised score of the operating point");
  AddReal(app, "--radius", args.radius, "place recognition radius in metres",
          CLI::NonNegativeNumber);
  app.add_flag("--json", args.json,
               "print the table as one JSON document: per vocabulary, per dataset, the\n"
               "metrics named as in the table and the CSV");
  app.footer(
      "Exit status: 0 success, 1 an error (missing data, unreadable vocabulary), 2 bad usage.");
}

// Checks the command line after parsing (the vocabulary list, the detector
// options, the output folder); fills the default data folder. Returns "" or
// what is wrong.
inline std::string CheckLoopEvalArgs(LoopEvalArgs* args) {
  if (args->vocabularies.empty()) return "--vocab needs at least one file";
  try {
    args->orb.Check();
    LoopEvalDetectorOptions(*args).Check();
  } catch (const Error& e) {
    return e.what();
  }
  if (std::string problem = OutputFolderProblem(args->out); !problem.empty()) return problem;
  if (args->data.empty()) {
    const char* env = std::getenv("HBRB_DATA_DIR");
    args->data = env && *env ? env : "../shared/data";
  }
  return {};
}

// Splits "NAME=FILE" (a NAME without '/'); names default to the file name up
// to its first dot, made unique.
inline void SplitVocabularyNames(std::vector<std::string>* paths, std::vector<std::string>* names) {
  for (std::string& path : *paths) {
    std::string name;
    const std::size_t equals = path.find('=');
    if (equals != std::string::npos && equals > 0 &&
        path.substr(0, equals).find('/') == std::string::npos) {
      name = path.substr(0, equals);
      path = path.substr(equals + 1);
    } else {
      name = std::filesystem::path(path).filename().string();
      name = name.substr(0, name.find('.'));
    }
    if (name.empty()) name = "vocabulary";
    std::string unique = name;
    for (int n = 2; std::find(names->begin(), names->end(), unique) != names->end(); ++n) {
      unique = name + "-" + std::to_string(n);
    }
    names->push_back(unique);
  }
}

inline std::string LoopEvalFixed(double value) {
  char text[32];
  std::snprintf(text, sizeof(text), "%.3f", value);
  return text;
}

inline void WriteLoopCurveCsv(const std::string& path, const SequenceEvalResult& result) {
  std::ofstream out(path);
  if (!out) throw Error(ErrorCode::kIo, path + ": cannot write");
  out << "curve,threshold,predictions,true_positives,precision,recall\n";
  auto write = [&out](const char* curve, const std::vector<PrPoint>& points) {
    for (const PrPoint& p : points) {
      out << curve << ',' << p.threshold << ',' << p.predictions << ',' << p.true_positives << ','
          << p.precision << ',' << p.recall << '\n';
    }
  };
  write("detector", result.detector_curve);
  write("top1", result.retrieval_curve);
  if (!out) throw Error(ErrorCode::kIo, path + ": write failed");
}

// Runs the evaluation, prints the markdown table on stdout and progress on
// stderr, and writes the CSV and PNG files. Throws Error.
inline void RunLoopEval(const LoopEvalArgs& args) {
  namespace fs = std::filesystem;
  const fs::path data = args.data;
  const fs::path rtabmap = data / "eval/rtabmap-loops";
  const fs::path kitti = data / "eval/kitti07";

  // Every input is read or checked before the long work: the ground truth,
  // the image lists, the poses and every vocabulary.
  const LoopGroundTruth truth = ReadLoopGroundTruth((rtabmap / "ground_truth.bmp").string());
  const std::vector<std::string> rtabmap_images = ListImages({(rtabmap / "images").string()});
  std::vector<std::string> kitti_images = ListImages({(kitti / "image_0").string()});
  const std::vector<std::array<double, 3>> positions =
      ReadPoseTranslations((kitti / "poses.txt").string());
  if (kitti_images.size() > positions.size()) kitti_images.resize(positions.size());
  std::vector<std::string> paths = args.vocabularies;
  std::vector<std::string> names;
  SplitVocabularyNames(&paths, &names);
  std::vector<VocabularyPtr> vocabularies;
  for (const std::string& path : paths) vocabularies.push_back(LoadVocabulary(path).vocabulary);
  fs::create_directories(args.out);

  const OrbOptions& orb = args.orb;
  std::cerr << "extracting " << rtabmap.string() << "\n";
  const std::vector<Frame> sequence = ExtractFrames(rtabmap_images, orb, args.threads);
  std::cerr << "extracting " << kitti.string() << "\n";
  const std::vector<Frame> kitti_frames = ExtractFrames(kitti_images, orb, args.threads);

  SequenceEvalOptions sequence_options;
  sequence_options.detector = LoopEvalDetectorOptions(args);
  PlaceRecognitionOptions place_options;
  place_options.radius = args.radius;

  struct Row {
    std::string name;
    std::vector<std::pair<std::string, double>> metrics;  // ("dataset metric", value)
  };
  std::vector<Row> rows;
  std::vector<NamedCurve> all_curves;
  for (std::size_t v = 0; v < paths.size(); ++v) {
    std::cerr << "evaluating " << names[v] << " (" << paths[v] << ")\n";
    const VocabularyPtr& vocabulary = vocabularies[v];
    const SequenceEvalResult loops =
        EvaluateLoopSequence(vocabulary, sequence, truth, sequence_options);
    const PlaceRecognitionResult place =
        EvaluatePlaceRecognition(*vocabulary, kitti_frames, positions, place_options);
    std::cerr << "  rtabmap statuses:";
    for (int s = 0; s < 5; ++s) {
      std::cerr << ' ' << LoopStatusName(static_cast<LoopStatus>(s)) << '='
                << loops.status_counts[static_cast<std::size_t>(s)];
    }
    std::cerr << "; detections " << loops.detections << ", right " << loops.true_positives << " of "
              << loops.frames_with_loops << " revisiting frames\n";
    const std::string base = (fs::path(args.out) / names[v]).string();
    WriteLoopCurveCsv(base + "_rtabmap_pr.csv", loops);
    // One colour per vocabulary in every plot: its detector curve solid, its
    // raw top-1 retrieval curve dashed, its operating point a diamond.
    const int color = static_cast<int>(v);
    const PrPoint operating_point{args.alpha, loops.detections, loops.true_positives,
                                  loops.precision, loops.recall};
    WritePrCurvePng(
        base + "_rtabmap_pr.png", "rtabmap-loops: " + names[v],
        {{"loop detector (min normalised score)", loops.detector_curve, color, false,
          operating_point},
         {"raw top-1 retrieval (score)", loops.retrieval_curve, color, true, std::nullopt}});
    all_curves.push_back(
        {names[v] + " detector", loops.detector_curve, color, false, operating_point});
    all_curves.push_back(
        {names[v] + " raw top-1", loops.retrieval_curve, color, true, std::nullopt});
    rows.push_back({names[v],
                    {{"rtabmap precision", loops.precision},
                     {"rtabmap recall", loops.recall},
                     {"rtabmap recall@100%P", loops.recall_at_full_precision},
                     {"rtabmap top-1 recall@100%P", loops.retrieval_recall_at_full_precision},
                     {"kitti07 recall@1", place.recall_at_1},
                     {"kitti07 recall@" + std::to_string(place_options.top), place.recall_at_n},
                     {"kitti07 top-1-distance-m", place.mean_top_distance}}});
  }
  WritePrCurvePng((fs::path(args.out) / "rtabmap_pr_all.png").string(),
                  "rtabmap-loops: all vocabularies", all_curves);
  // The same curves one kind at a time, easier to compare across vocabularies.
  std::vector<NamedCurve> detector_curves;
  std::vector<NamedCurve> retrieval_curves;
  for (const NamedCurve& curve : all_curves) {
    (curve.thin ? retrieval_curves : detector_curves).push_back(curve);
  }
  for (NamedCurve& curve : retrieval_curves) curve.thin = false;
  WritePrCurvePng((fs::path(args.out) / "rtabmap_pr_detector.png").string(),
                  "rtabmap-loops: loop detector, all vocabularies", detector_curves);
  WritePrCurvePng((fs::path(args.out) / "rtabmap_pr_top1.png").string(),
                  "rtabmap-loops: raw top-1 retrieval, all vocabularies", retrieval_curves);

  const std::string csv_path = (fs::path(args.out) / "loop_eval.csv").string();
  std::ofstream csv(csv_path);
  if (!csv) throw Error(ErrorCode::kIo, csv_path + ": cannot write");
  csv << "vocabulary,dataset,metric,value\n";
  if (args.json) {
    nlohmann::json table = nlohmann::json::array();
    for (const Row& row : rows) {
      nlohmann::json datasets = nlohmann::json::object();
      for (const auto& [metric, value] : row.metrics) {
        const std::size_t space = metric.find(' ');
        datasets[metric.substr(0, space)][metric.substr(space + 1)] = value;
        csv << row.name << ',' << metric.substr(0, space) << ',' << metric.substr(space + 1) << ','
            << value << '\n';
      }
      table.push_back({{"vocabulary", row.name}, {"datasets", datasets}});
    }
    std::cout << nlohmann::json{{"vocabularies", table}}.dump(2) << '\n';
    if (!csv) throw Error(ErrorCode::kIo, csv_path + ": write failed");
    std::cerr << "wrote " << csv_path << " and the PR curves in " << args.out << "\n";
    return;
  }
  std::cout << "| vocabulary |";
  for (const auto& [metric, value] : rows.front().metrics) std::cout << ' ' << metric << " |";
  std::cout << "\n|---|";
  for (std::size_t m = 0; m < rows.front().metrics.size(); ++m) std::cout << "---|";
  std::cout << '\n';
  for (const Row& row : rows) {
    std::cout << "| " << row.name << " |";
    for (const auto& [metric, value] : row.metrics) {
      std::cout << ' ' << LoopEvalFixed(value) << " |";
      const std::size_t space = metric.find(' ');
      csv << row.name << ',' << metric.substr(0, space) << ',' << metric.substr(space + 1) << ','
          << value << '\n';
    }
    std::cout << '\n';
  }
  if (!csv) throw Error(ErrorCode::kIo, csv_path + ": write failed");
  std::cerr << "wrote " << csv_path << " and the PR curves in " << args.out << "\n";
}

// The whole command on argv[first..argc): 0 on success, 1 on an error, 2 on
// a bad command line. `program` names the command in messages.
inline int LoopEvalMain(const std::string& program, int argc, char** argv, int first) {
  LoopEvalArgs args;
  CLI::App app(std::string(), program);
  AddLoopEvalOptions(app, args);
  if (const int code = ParseCli(app, argc, argv, first); code >= 0) return code;
  if (const std::string problem = CheckLoopEvalArgs(&args); !problem.empty()) {
    return CliUsageError(app, problem);
  }
  try {
    RunLoopEval(args);
    return 0;
  } catch (const Error& e) {
    std::cerr << program << ": " << ErrorCodeName(e.code()) << ": " << e.what() << "\n";
    return 1;
  } catch (const std::exception& e) {
    std::cerr << program << ": " << e.what() << "\n";
    return 1;
  }
}

}  // namespace hbrb::tools
