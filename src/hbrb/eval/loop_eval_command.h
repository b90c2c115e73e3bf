// The loop-detection evaluation command shared by `hbrb_eval loops` and
// hbrb_loop_eval: loop detection and place recognition of one or more
// vocabularies on the shared real sequences, as one comparison table.
#pragma once

#include <algorithm>
#include <array>
#include <cstdio>
#include <cstdlib>
#include <exception>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <string>
#include <utility>
#include <vector>

#include "hbrb/eval/loop_eval.h"
#include "hbrb/features/features.h"
#include "hbrb/io/io.h"
#include "hbrb/util/error.h"

namespace hbrb::tools {

// The usage text, `program` being the command line that starts the command.
inline std::string LoopEvalUsage(const std::string& program) {
  return "usage: " + program + R"( --vocab FILE... [options]

Runs data/eval/rtabmap-loops through loop detection (precision, recall, recall at
100% precision, raw top-1 retrieval curve) and data/eval/kitti07 as place
recognition (even frames the map, odd frames the queries: recall@1, recall@5
within 5 m) for every vocabulary, and prints one markdown table.

  --vocab [NAME=]FILE... vocabulary files (any readable format), optionally named
                         (default name: the file name up to its first dot)
  --data DIR             shared data folder ($HBRB_DATA_DIR, else ../shared/data)
  -o, --out DIR          output folder for CSV and PNG files (loop_eval)
  --threads N            feature extraction threads, 0 = all (0)
  --features N           ORB features per image (1000)
  --levelsup N           FeatureVector level of the geometric check (2)
  --consistency N        consecutive consistent queries needed (3)
  --min-inliers N        RANSAC inliers needed (12)
  --alpha X              minimum normalised score of the operating point (0.3)
  --radius X             place recognition radius in metres (5)
  --help                 this text
)";
}

struct LoopEvalArgs {
  std::vector<std::string> vocabularies;  // "[NAME=]FILE" as given.
  std::string data;                       // Shared data folder.
  std::string out = "loop_eval";          // Output folder of the CSV and PNG files.
  int threads = 0;                        // Feature extraction threads, 0: all.
  int features = 1000;                    // ORB features per image.
  int levelsup = 2;                       // FeatureVector level of the geometric check.
  int consistency = 3;                    // Consecutive consistent queries needed.
  int min_inliers = 12;                   // RANSAC inliers needed.
  double alpha = 0.3;                     // Minimum normalised score of the operating point.
  double radius = 5;                      // Place recognition radius in metres.
};

[[noreturn]] inline void LoopEvalUsageError(const std::string& program,
                                            const std::string& message) {
  std::cerr << program << ": " << message << "\n\n" << LoopEvalUsage(program);
  std::exit(2);
}

inline double ParseLoopEvalNumber(const std::string& program, const std::string& flag,
                                  const std::string& text) {
  try {
    std::size_t used = 0;
    const double value = std::stod(text, &used);
    if (used == text.size()) return value;
  } catch (const std::exception&) {
  }
  LoopEvalUsageError(program, flag + ": '" + text + "' is not a number");
}

inline int ParseLoopEvalInt(const std::string& program, const std::string& flag,
                            const std::string& text) {
  const double value = ParseLoopEvalNumber(program, flag, text);
  if (value != static_cast<int>(value)) {
    LoopEvalUsageError(program, flag + ": '" + text + "' is not an integer");
  }
  return static_cast<int>(value);
}

// Parses argv[first..argc); prints the usage and exits (0 for --help, 2 for
// a bad command line).
inline LoopEvalArgs ParseLoopEvalArgs(const std::string& program, int argc, char** argv,
                                      int first) {
  LoopEvalArgs args;
  for (int i = first; i < argc; ++i) {
    std::string flag = argv[i];
    if (flag == "--help") {
      std::cout << LoopEvalUsage(program);
      std::exit(0);
    }
    if (flag == "-o") flag = "--out";
    if (flag == "--vocab") {
      while (i + 1 < argc && std::string(argv[i + 1]).rfind("--", 0) != 0 &&
             std::string(argv[i + 1]) != "-o") {
        args.vocabularies.push_back(argv[++i]);
      }
      continue;
    }
    if (i + 1 >= argc) LoopEvalUsageError(program, flag + " needs a value");
    const std::string value = argv[++i];
    if (flag == "--data") {
      args.data = value;
    } else if (flag == "--out") {
      args.out = value;
    } else if (flag == "--threads") {
      args.threads = ParseLoopEvalInt(program, flag, value);
    } else if (flag == "--features") {
      args.features = ParseLoopEvalInt(program, flag, value);
    } else if (flag == "--levelsup") {
      args.levelsup = ParseLoopEvalInt(program, flag, value);
    } else if (flag == "--consistency") {
      args.consistency = ParseLoopEvalInt(program, flag, value);
    } else if (flag == "--min-inliers") {
      args.min_inliers = ParseLoopEvalInt(program, flag, value);
    } else if (flag == "--alpha") {
      args.alpha = ParseLoopEvalNumber(program, flag, value);
    } else if (flag == "--radius") {
      args.radius = ParseLoopEvalNumber(program, flag, value);
    } else {
      LoopEvalUsageError(program, "unknown option '" + flag + "'");
    }
  }
  if (args.vocabularies.empty()) LoopEvalUsageError(program, "--vocab needs at least one file");
  if (args.features < 1) LoopEvalUsageError(program, "--features must be >= 1");
  if (args.min_inliers < 1) LoopEvalUsageError(program, "--min-inliers must be >= 1");
  if (args.data.empty()) {
    const char* env = std::getenv("HBRB_DATA_DIR");
    args.data = env && *env ? env : "../shared/data";
  }
  return args;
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
  fs::create_directories(args.out);

  OrbOptions orb;
  orb.max_features = args.features;
  std::cerr << "extracting " << rtabmap.string() << "\n";
  const LoopGroundTruth truth = ReadLoopGroundTruth((rtabmap / "ground_truth.bmp").string());
  const std::vector<Frame> sequence =
      ExtractFrames(ListImages({(rtabmap / "images").string()}), orb, args.threads);
  std::cerr << "extracting " << kitti.string() << "\n";
  std::vector<std::string> kitti_images = ListImages({(kitti / "image_0").string()});
  const std::vector<std::array<double, 3>> positions =
      ReadPoseTranslations((kitti / "poses.txt").string());
  if (kitti_images.size() > positions.size()) kitti_images.resize(positions.size());
  const std::vector<Frame> kitti_frames = ExtractFrames(kitti_images, orb, args.threads);

  SequenceEvalOptions sequence_options;
  sequence_options.detector.geometry.levelsup = args.levelsup;
  sequence_options.detector.temporal_consistency = args.consistency;
  sequence_options.detector.geometry.min_inliers = static_cast<std::size_t>(args.min_inliers);
  sequence_options.detector.min_normalized_score = args.alpha;
  PlaceRecognitionOptions place_options;
  place_options.radius = args.radius;

  std::vector<std::string> paths = args.vocabularies;
  std::vector<std::string> names;
  SplitVocabularyNames(&paths, &names);
  struct Row {
    std::string name;
    std::vector<std::pair<std::string, double>> metrics;  // ("dataset metric", value)
  };
  std::vector<Row> rows;
  std::vector<NamedCurve> all_curves;
  for (std::size_t v = 0; v < paths.size(); ++v) {
    std::cerr << "evaluating " << names[v] << " (" << paths[v] << ")\n";
    const VocabularyPtr vocabulary = LoadVocabulary(paths[v]).vocabulary;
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
    WritePrCurvePng(base + "_rtabmap_pr.png", "rtabmap-loops: " + names[v],
                    {{"loop detector (min normalised score)", loops.detector_curve, 0},
                     {"raw top-1 retrieval (score)", loops.retrieval_curve, 1, true}});
    all_curves.push_back({names[v] + " detector", loops.detector_curve, static_cast<int>(v)});
    all_curves.push_back(
        {names[v] + " raw top-1", loops.retrieval_curve, static_cast<int>(v), true});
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

// The whole command on argv[first..argc): 0 on success, 1 on an error, 2 (by
// exit) on a bad command line. `program` names the command in messages.
inline int LoopEvalMain(const std::string& program, int argc, char** argv, int first) {
  const LoopEvalArgs args = ParseLoopEvalArgs(program, argc, argv, first);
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
