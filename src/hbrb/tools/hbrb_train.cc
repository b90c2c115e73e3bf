// hbrb_train: trains a vocabulary from images and/or descriptor files.
#include <unistd.h>

#include <CLI/CLI.hpp>
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <iostream>
#include <limits>
#include <string>
#include <vector>

#include "hbrb/eval/loop_eval_command.h"
#include "hbrb/features/features.h"
#include "hbrb/features/orb_flags.h"
#include "hbrb/io/io.h"
#include "hbrb/train/descriptor_file.h"
#include "hbrb/train/train.h"
#include "hbrb/util/error.h"

namespace {

std::string Megabytes(std::size_t bytes) {
  char buffer[32];
  std::snprintf(buffer, sizeof(buffer), "%.1f MB", static_cast<double>(bytes) / 1048576.0);
  return buffer;
}

class ProgressLine {
 public:
  explicit ProgressLine(bool quiet) : quiet_(quiet), terminal_(isatty(STDERR_FILENO) != 0) {}
  void Show(const std::string& text) {
    if (quiet_) return;
    const auto now = std::chrono::steady_clock::now();
    if (terminal_) {
      std::fprintf(stderr, "\r\033[K%s", text.c_str());
      shown_ = true;
    } else if (now - last_ >= std::chrono::seconds(2)) {
      std::fprintf(stderr, "%s\n", text.c_str());
      last_ = now;
    }
  }
  void Done() {
    if (shown_) std::fprintf(stderr, "\n");
    shown_ = false;
  }

 private:
  bool quiet_;
  bool terminal_;
  bool shown_ = false;
  std::chrono::steady_clock::time_point last_{};
};

std::string Bar(double fraction) {
  const int width = 30;
  const int filled = static_cast<int>(fraction * width + 0.5);
  std::string bar = "[";
  for (int i = 0; i < width; ++i) bar += i < filled ? '#' : '.';
  return bar + "]";
}

// The command line.
struct Args {
  std::vector<std::string> images;
  std::vector<std::string> descriptors;
  std::string save_descriptors;
  std::string output;
  std::string format;
  std::string stats;
  std::string clusterer = "hbrb";
  std::string weighting = "tf-idf";
  std::string scoring = "l1";
  bool quiet = false;
};

void AddOptions(CLI::App& app, Args& args, hbrb::TrainOptions& options, hbrb::OrbOptions& orb) {
  using hbrb::tools::AddNumber;
  app.formatter(std::make_shared<hbrb::tools::UsageFormatter>(
      "usage: hbrb_train [--images DIR_OR_LIST...] [--descriptors FILE...] -o OUT [options]"));
  app.set_version_flag("--version", std::string("hbrb_train ") + HBRB_VERSION);
  app.description("Trains a vocabulary from images and/or descriptor files (at least one).");

  const std::string inputs = "inputs (at least one)";
  app.add_option("--images", args.images, "image folders (searched recursively) or list files")
      ->group(inputs);
  app.add_option("--descriptors", args.descriptors,
                 "descriptor files (see src/hbrb/train/descriptor_file.h)")
      ->group(inputs);
  app.add_option("--save-descriptors", args.save_descriptors,
                 "also write every training descriptor to FILE")
      ->check(hbrb::tools::WritableFile())
      ->group(inputs);

  const std::string tree = "tree";
  AddNumber(app, "--k", options.k, "branching factor", hbrb::kTrainMinK, hbrb::kTrainMaxK)
      ->group(tree);
  AddNumber(app, "--L", options.L, "depth", hbrb::kTrainMinL, hbrb::kTrainMaxL)->group(tree);
  app.add_option("--clusterer", args.clusterer, "clustering algorithm")
      ->check(CLI::IsMember({"hbrb", "kmajority", "local-brb", "consistent"}))
      ->capture_default_str()
      ->group(tree);
  AddNumber(app, "--max-iterations", options.max_iterations, "iteration cap per node", 1, 1 << 30)
      ->group(tree);
  hbrb::tools::AddReal(app, "--tolerance", options.tolerance,
                       "real k-means stop: largest squared centre shift", CLI::NonNegativeNumber)
      ->group(tree);
  hbrb::tools::AddReal(
      app, "--relative-tolerance", options.relative_tolerance,
      "k-means (and consistent's Hamming polish) stop: relative decrease of the objective, 0 = off",
      CLI::Range(0.0, 1.0))
      ->group(tree);
  AddNumber(app, "--seed", options.seed, "random seed", std::uint64_t{0},
            std::numeric_limits<std::uint64_t>::max())
      ->group(tree);
  AddNumber(app, "--threads", options.threads, "worker threads, 0 = all", 0, 4096)->group(tree);
  app.add_option("--weighting", args.weighting, "weighting of the vocabulary")
      ->check(CLI::IsMember({"tf-idf", "tf", "idf", "binary"}))
      ->capture_default_str()
      ->group(tree);
  app.add_option("--scoring", args.scoring, "scoring of the vocabulary")
      ->check(CLI::IsMember({"l1", "l2", "chi-square", "kl", "bhattacharyya", "dot-product"}))
      ->capture_default_str()
      ->group(tree);

  const std::string output = "output";
  app.add_option("-o,--output", args.output,
                 "vocabulary file: .hbrb, .txt, .bin, .yml/.yaml, .fbow or .dbow3, + .gz to "
                 "compress")
      ->required()
      ->check(hbrb::tools::WritableFile())
      ->group(output);
  app.add_option("--format", args.format, "output format (default: from the extension)")
      ->check(CLI::IsMember({"native", "orbslam-txt", "orbslam-bin", "yaml", "fbow", "dbow3"}))
      ->group(output);
  app.add_option("--stats", args.stats, "training statistics as JSON (default OUT.stats.json)")
      ->check(hbrb::tools::WritableFile())
      ->group(output);
  app.add_flag("--quiet", args.quiet, "no progress output")->group(output);

  hbrb::cli::AddOrbFlags(app, orb);
  app.footer(
      "Exit status: 0 success, 1 an error (unreadable input, failed training), 2 bad usage.");
}

}  // namespace

int main(int argc, char** argv) {
  Args args;
  hbrb::TrainOptions options;
  hbrb::OrbOptions orb;
  CLI::App app(std::string(), "hbrb_train");
  AddOptions(app, args, options, orb);
  if (const int code = hbrb::tools::ParseCli(app, argc, argv); code >= 0) return code;
  if (args.images.empty() && args.descriptors.empty()) {
    return hbrb::tools::CliUsageError(app, "give --images and/or --descriptors");
  }
  const std::string& output = args.output;
  const bool quiet = args.quiet;
  const std::string stats_path = args.stats.empty() ? output + ".stats.json" : args.stats;
  // Everything about the command line is checked before the extraction and
  // the training, which can take long.
  hbrb::VocabularyFormat format;
  try {
    options.polish_iterations = options.max_iterations;
    options.clusterer = hbrb::ParseClusterer(args.clusterer);
    options.weighting = hbrb::ParseWeighting(args.weighting);
    options.scoring = hbrb::ParseScoring(args.scoring);
    options.Check();
    format = args.format.empty() ? hbrb::FormatFromExtension(output)
                                 : hbrb::ParseWritableFormat(args.format);
    if (format == hbrb::VocabularyFormat::kFbow &&
        (options.scoring != hbrb::ScoringType::kL1 ||
         options.weighting != hbrb::WeightingType::kTfIdf)) {
      throw hbrb::Error(hbrb::ErrorCode::kInvalidArgument,
                        "FBoW files hold only l1 scoring with tf-idf weighting (FBoW scores no "
                        "other way); choose another format or --scoring l1 --weighting tf-idf");
    }
  } catch (const hbrb::Error& e) {
    return hbrb::tools::CliUsageError(app, e.what());
  }
  if (const std::string problem = hbrb::tools::OutputPathProblem(stats_path); !problem.empty()) {
    return hbrb::tools::CliUsageError(app, problem);
  }
  try {
    const auto start = std::chrono::steady_clock::now();
    for (const std::string& file : args.descriptors) hbrb::tools::CheckInputFile(file);
    const std::vector<std::string> paths =
        args.images.empty() ? std::vector<std::string>{} : hbrb::ListImages(args.images);

    ProgressLine line(quiet);
    hbrb::TrainingSet data;
    double extraction_seconds = 0;
    if (!args.images.empty()) {
      hbrb::ExtractionReport report;
      data = hbrb::ExtractTrainingSet(
          paths, orb, options.threads, &report, [&](std::size_t done, std::size_t total) {
            line.Show("extracting ORB " + Bar(double(done) / total) + " " + std::to_string(done) +
                      "/" + std::to_string(total) + " images");
          });
      line.Done();
      extraction_seconds = report.seconds;
      for (const std::string& skipped : report.skipped) {
        std::cerr << "hbrb_train: skipped unreadable image " << skipped << "\n";
      }
      if (!quiet) {
        std::cerr << "images: " << report.images_listed << " listed, " << report.images_used
                  << " used, " << report.skipped.size() << " unreadable, "
                  << report.images_without_features << " without features; " << report.descriptors
                  << " descriptors in " << report.seconds << " s\n";
      }
    }
    for (const std::string& file : args.descriptors) {
      hbrb::TrainingSet more = hbrb::ReadDescriptorFile(file);
      if (!quiet)
        std::cerr << file << ": " << more.num_images() << " images, " << more.size()
                  << " descriptors\n";
      if (data.size() == 0) {
        data = std::move(more);
      } else {
        hbrb::AppendTrainingSet(&data, more);
      }
    }
    if (data.size() == 0)
      throw hbrb::Error(hbrb::ErrorCode::kInvalidArgument, "no descriptors to train on");
    if (!args.save_descriptors.empty()) hbrb::WriteDescriptorFile(args.save_descriptors, data);

    hbrb::TrainCallbacks callbacks;
    callbacks.on_progress = [&](const hbrb::TrainProgress& p) {
      const double fraction =
          p.descriptors_total == 0 ? 0 : double(p.descriptors_processed) / p.descriptors_total;
      char text[200];
      std::snprintf(
          text, sizeof(text), "%s level %d %s %zu nodes, %.1f s elapsed%s", p.stage.c_str(),
          p.level, Bar(fraction).c_str(), p.nodes_done, p.elapsed_seconds,
          p.remaining_seconds >= 0
              ? (", ~" + std::to_string(static_cast<int>(p.remaining_seconds + 0.5)) + " s left")
                    .c_str()
              : "");
      line.Show(text);
    };
    const std::size_t images = data.num_images();
    hbrb::TrainResult result = hbrb::TrainVocabulary(std::move(data), options, callbacks);
    line.Done();
    hbrb::SaveVocabulary(*result.vocabulary, output, format);
    const double total_seconds =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    const hbrb::TrainStats& s = result.stats;
    const std::size_t peak = hbrb::PeakResidentBytes();
    {
      std::ofstream json(stats_path);
      json << "{\n"
           << "  \"clusterer\": \"" << hbrb::ClustererName(options.clusterer) << "\",\n"
           << "  \"k\": " << options.k << ",\n  \"L\": " << options.L << ",\n"
           << "  \"seed\": " << options.seed << ",\n"
           << "  \"images\": " << images << ",\n  \"descriptors\": " << s.descriptors << ",\n"
           << "  \"nodes\": " << s.nodes << ",\n  \"words\": " << s.words << ",\n"
           << "  \"dead_words\": " << s.dead_words << ",\n"
           << "  \"zero_weight_words\": " << s.zero_weight_words << ",\n"
           << "  \"mismatched\": " << s.mismatched << ",\n"
           << "  \"mismatch_share\": " << double(s.mismatched) / s.descriptors << ",\n"
           << "  \"training_distortion\": " << s.mean_distortion << ",\n"
           << "  \"extraction_seconds\": " << extraction_seconds << ",\n"
           << "  \"clustering_seconds\": " << s.clustering_seconds << ",\n"
           << "  \"clustering_cpu_seconds\": " << s.clustering_cpu_seconds << ",\n"
           << "  \"weighting_seconds\": " << s.weighting_seconds << ",\n"
           << "  \"total_seconds\": " << total_seconds << ",\n"
           << "  \"peak_rss_bytes\": " << peak << "\n}\n";
      if (!json) std::cerr << "hbrb_train: cannot write " << stats_path << "\n";
    }
    std::printf(
        "%s: %s k=%d L=%d, %zu images, %zu descriptors, %zu nodes, %zu words, %zu dead words "
        "(%.2f%%), %.2f%% train/query mismatch, mean training distortion %.2f; clustering %.2f s, "
        "weighting %.2f s, total %.2f s, peak memory %s; identity %08x\n",
        output.c_str(), hbrb::ClustererName(options.clusterer), options.k, options.L, images,
        s.descriptors, s.nodes, s.words, s.dead_words, 100.0 * s.dead_words / s.words,
        100.0 * s.mismatched / s.descriptors, s.mean_distortion, s.clustering_seconds,
        s.weighting_seconds, total_seconds, Megabytes(peak).c_str(), result.vocabulary->checksum());
    return 0;
  } catch (const hbrb::Error& e) {
    std::cerr << "hbrb_train: " << hbrb::ErrorCodeName(e.code()) << ": " << e.what() << "\n";
    return 1;
  }
}
