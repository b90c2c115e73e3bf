// hbrb_eval: compares vocabularies on held-out images or, with
// --homographies, at word repeatability on real viewpoint changes; `hbrb_eval
// loops` compares them at loop detection and place recognition on real
// sequences.
#include <CLI/CLI.hpp>
#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <iostream>
#include <map>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <vector>

#include "hbrb/eval/evaluate.h"
#include "hbrb/eval/homography_eval.h"
#include "hbrb/eval/loop_eval_command.h"
#include "hbrb/features/features.h"
#include "hbrb/features/orb_flags.h"
#include "hbrb/io/io.h"
#include "hbrb/util/error.h"
#include "hbrb/util/limits.h"

namespace {

// The command line.
struct Args {
  std::vector<std::string> vocabularies;
  std::vector<std::string> images;
  std::vector<std::string> distractors;
  std::vector<std::string> homographies;  // Sequence folders (the second form).
  std::size_t limit = 0;
  std::string csv = "hbrb_eval.csv";
  bool json = false;  // The tables as one JSON document instead of markdown.
  hbrb::EvalOptions options;
  hbrb::HomographyEvalOptions homography;  // Features and seed copied from `options`.
};

// One vocabulary under evaluation.
struct Row {
  std::string path;
  std::string name;
  std::string clusterer;
  int L = 0;
  hbrb::VocabularyPtr vocabulary;
  std::map<std::string, nlohmann::json> stats;  // From FILE.stats.json, when present.
  hbrb::EvalResult result;
};

std::string Fixed(double v, int digits) {
  char buffer[64];
  std::snprintf(buffer, sizeof(buffer), "%.*f", digits, v);
  return buffer;
}

std::string BaseName(const std::string& path) {
  const std::size_t slash = path.find_last_of('/');
  return slash == std::string::npos ? path : path.substr(slash + 1);
}

void AddOptions(CLI::App& app, Args& args) {
  using hbrb::tools::AddNumber;
  using hbrb::tools::AddReal;
  hbrb::EvalOptions& options = args.options;
  app.formatter(std::make_shared<hbrb::tools::UsageFormatter>(
      "usage: hbrb_eval --vocab FILE... --images DIR_OR_LIST... [options]\n"
      "       hbrb_eval --vocab FILE... --homographies DIR... [options]\n"
      "       hbrb_eval loops --vocab [NAME=]FILE... [options]"));
  app.set_version_flag("--version", std::string("hbrb_eval ") + HBRB_VERSION);
  app.description(
      "The first form compares vocabularies on held-out images and their synthetic\n"
      "revisits. The second measures word repeatability on image sequences in the\n"
      "HPatches / Oxford layout (images 1..N, homographies H_1_k or H1tokp from image 1\n"
      "to image k): true correspondences in the same word, at the leaves and one and two\n"
      "levels up, against random pairs. `hbrb_eval loops` runs data/eval/rtabmap-loops\n"
      "through loop detection and data/eval/kitti07 as place recognition for every\n"
      "vocabulary and prints one table (options: `hbrb_eval loops --help`).");
  app.add_option("--vocab", args.vocabularies,
                 "vocabularies to compare (any readable format); a FILE.stats.json written\n"
                 "by hbrb_train next to one adds its training time, peak memory and\n"
                 "train/query mismatch")
      ->required();
  app.add_option("--images", args.images,
                 "held-out images (the database; each gets one synthetic revisit)");
  app.add_option("--homographies", args.homographies,
                 "sequence folders: images k.EXT or imgk.EXT (k = 1..N) and, for every\n"
                 "k >= 2, H_1_k or H1tokp holding the 3x3 homography image 1 -> image k");
  AddReal(app, "--match-radius", args.homography.match_radius,
          "--homographies: pixels within which a mapped keypoint corresponds",
          CLI::Range(0.1, 1000.0));
  AddReal(app, "--max-scale-ratio", args.homography.max_scale_ratio,
          "--homographies: corresponding keypoint sizes (after the homography's local\n"
          "scale) differ by at most this factor (1..100); 0 follows the pyramid:\n"
          "1.25 x --scale-factor, 1.5 at ORB's 1.2",
          CLI::Validator(
              [](std::string& text) -> std::string {
                double ratio = 0;
                CLI::detail::lexical_cast(text, ratio);  // AddReal's check: finite.
                if (ratio == 0 || (ratio >= 1 && ratio <= 100)) return {};
                return "expects 0 or a ratio from 1 to 100, got " + text;
              },
              "0 or 1..100", "SCALE_RATIO"));
  app.add_option("--distractors", args.distractors, "extra database images");
  AddNumber(app, "--limit", args.limit, "use at most N held-out images, 0 = all", std::size_t{0},
            std::numeric_limits<std::size_t>::max());
  AddNumber(app, "--seed", options.seed, "seed of the revisits and random pairs", std::uint64_t{0},
            std::numeric_limits<std::uint64_t>::max());
  AddNumber(app, "--threads", options.threads, "worker threads, 0 = all", 0, 4096);
  AddNumber(app, "--levelsup", options.levelsup, "FeatureVector level above the words", 0,
            hbrb::kMaxDepth);
  AddNumber(app, "--random-pairs", options.random_pairs,
            "random pairs for the collision rate (--homographies: per sequence)", std::size_t{1},
            std::size_t{1} << 32);
  hbrb::cli::AddOrbFlags(app, options.orb);
  app.add_flag("--json", args.json,
               "print the tables as one JSON document (the CSV's column names)");
  app.add_option("--csv", args.csv, "write the results as CSV")
      ->capture_default_str()
      ->check(hbrb::tools::WritableFile());
  app.footer(
      "Exit status: 0 success, 1 an error (unreadable vocabulary, images or sequence), 2 bad "
      "usage.");
}

// Reads every input before the long work: the image lists, every vocabulary
// and its training statistics. Throws Error.
std::vector<Row> LoadInputs(const Args& args, std::vector<std::string>* images,
                            std::vector<std::string>* distractors) {
  *images = hbrb::ListImages(args.images);
  if (args.limit > 0 && images->size() > args.limit) images->resize(args.limit);
  if (!args.distractors.empty()) *distractors = hbrb::ListImages(args.distractors);
  std::vector<Row> rows;
  for (const std::string& path : args.vocabularies) {
    Row row;
    row.path = path;
    row.name = BaseName(path);
    row.vocabulary = hbrb::LoadVocabulary(path).vocabulary;
    row.L = row.vocabulary->L();
    const std::string stats_path = path + ".stats.json";
    std::ifstream stats_file(stats_path);
    if (stats_file) {
      nlohmann::json stats;
      try {
        stats = nlohmann::json::parse(stats_file);
      } catch (const nlohmann::json::exception& e) {
        throw hbrb::Error(hbrb::ErrorCode::kCorrupt, stats_path + ": " + e.what());
      }
      if (!stats.is_object()) {
        throw hbrb::Error(hbrb::ErrorCode::kCorrupt, stats_path + ": not a JSON object");
      }
      for (const char* key :
           {"clusterer", "mismatch_share", "clustering_seconds", "clustering_cpu_seconds",
            "total_seconds", "peak_rss_bytes", "dead_words"}) {
        if (stats.contains(key)) row.stats[key] = stats[key];
      }
    }
    const auto clusterer = row.stats.find("clusterer");
    row.clusterer = clusterer != row.stats.end() && clusterer->second.is_string()
                        ? clusterer->second.get<std::string>()
                        : "-";
    rows.push_back(std::move(row));
  }
  return rows;
}

// Prepares the held-out set and evaluates every vocabulary on it.
void Evaluate(const std::vector<std::string>& images, const std::vector<std::string>& distractors,
              const hbrb::EvalOptions& options, std::vector<Row>* rows) {
  std::cerr << "preparing " << images.size() << " held-out images, their revisits and "
            << distractors.size() << " distractors...\n";
  const hbrb::EvalSet set = hbrb::PrepareEvalSet(images, distractors, options);
  std::cerr << set.originals.num_images() << " images, " << set.originals.size() << " descriptors, "
            << set.true_pairs.size() << " true pairs, " << set.random_pairs.size()
            << " random pairs (" << Fixed(set.seconds, 1) << " s)\n";
  for (Row& row : *rows) {
    row.result = hbrb::EvaluateVocabulary(*row.vocabulary, set, options);
    std::cerr << row.path << ": evaluated in " << Fixed(row.result.seconds, 1) << " s\n";
  }
}

// A statistic of hbrb_train as a number (scaled and rounded), "-" when absent.
std::string Stat(const Row& row, const std::string& key, double scale, int digits) {
  const auto it = row.stats.find(key);
  if (it == row.stats.end() || !it->second.is_number()) return "-";
  return Fixed(it->second.get<double>() * scale, digits);
}

// A statistic of hbrb_train as written, "" when absent.
std::string RawStat(const Row& row, const std::string& key) {
  const auto it = row.stats.find(key);
  if (it == row.stats.end()) return {};
  return it->second.is_string() ? it->second.get<std::string>() : it->second.dump();
}

int MaxDepth(const std::vector<Row>& rows) {
  int max_l = 0;
  for (const Row& row : rows) max_l = std::max(max_l, row.L);
  return max_l;
}

// The markdown tables on stdout.
void PrintTables(const std::vector<Row>& rows) {
  std::cout << "| vocabulary | clusterer | L | train s | train CPU s | peak MB | words | dead % "
               "| distortion "
               "| mismatch % | entropy | word rep | word coll | FV rep | FV coll | R@1 | R@5 | "
               "R@10 | MRR |\n"
            << "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n";
  for (const Row& row : rows) {
    const hbrb::EvalResult& r = row.result;
    const bool has_fv = r.fv_depth >= 1;
    std::cout << "| " << row.name << " | " << row.clusterer << " | " << row.L << " | "
              << Stat(row, "clustering_seconds", 1, 2) << " | "
              << Stat(row, "clustering_cpu_seconds", 1, 2) << " | "
              << Stat(row, "peak_rss_bytes", 1.0 / 1048576.0, 0) << " | " << r.words << " | "
              << Fixed(100.0 * r.dead_words / r.words, 2) << " | " << Fixed(r.mean_distortion, 2)
              << " | " << Stat(row, "mismatch_share", 100, 2) << " | "
              << Fixed(r.occupancy_entropy_bits, 2) << " | " << Fixed(r.word_repeatability, 4)
              << " | " << Fixed(r.word_collision, 5) << " | "
              << (has_fv ? Fixed(r.level_repeatability[r.fv_depth - 1], 4) : std::string("-"))
              << " | " << (has_fv ? Fixed(r.level_collision[r.fv_depth - 1], 5) : std::string("-"))
              << " | " << Fixed(r.recall_at_1, 3) << " | " << Fixed(r.recall_at_5, 3) << " | "
              << Fixed(r.recall_at_10, 3) << " | " << Fixed(r.mrr, 4) << " |\n";
  }
  std::cout << "\n"
            << (rows.empty() ? 0 : rows[0].result.true_pairs) << " true pairs, "
            << (rows.empty() ? 0 : rows[0].result.random_pairs) << " random pairs, "
            << (rows.empty() ? 0 : rows[0].result.queries) << " queries against "
            << (rows.empty() ? 0 : rows[0].result.database) << " database images.\n";
  std::cout << "\nrepeatability / collision per depth:\n\n| vocabulary |";
  const int max_l = MaxDepth(rows);
  for (int d = 1; d <= max_l; ++d) std::cout << " depth " << d << " |";
  std::cout << "\n|---|";
  for (int d = 1; d <= max_l; ++d) std::cout << "---|";
  std::cout << "\n";
  for (const Row& row : rows) {
    std::cout << "| " << row.name << " |";
    for (int d = 1; d <= max_l; ++d) {
      if (d <= static_cast<int>(row.result.level_repeatability.size())) {
        std::cout << " " << Fixed(row.result.level_repeatability[d - 1], 4) << " / "
                  << Fixed(row.result.level_collision[d - 1], 5) << " |";
      } else {
        std::cout << " - |";
      }
    }
    std::cout << "\n";
  }
}

// The tables as one JSON document, keys named as the CSV's columns; the
// training statistics null where FILE.stats.json lacks them.
void PrintJson(const std::vector<Row>& rows) {
  nlohmann::json vocabularies = nlohmann::json::array();
  for (const Row& row : rows) {
    const hbrb::EvalResult& r = row.result;
    const bool has_fv = r.fv_depth >= 1;
    auto stat = [&](const std::string& key) {
      const auto it = row.stats.find(key);
      return it == row.stats.end() ? nlohmann::json() : it->second;
    };
    nlohmann::json depths = nlohmann::json::array();
    for (std::size_t d = 0; d < r.level_repeatability.size(); ++d) {
      depths.push_back({{"depth", d + 1},
                        {"repeatability", r.level_repeatability[d]},
                        {"collision", r.level_collision[d]}});
    }
    vocabularies.push_back(
        {{"vocabulary", row.name},
         {"file", row.path},
         {"clusterer", row.clusterer},
         {"L", row.L},
         {"clustering_seconds", stat("clustering_seconds")},
         {"clustering_cpu_seconds", stat("clustering_cpu_seconds")},
         {"total_train_seconds", stat("total_seconds")},
         {"peak_rss_bytes", stat("peak_rss_bytes")},
         {"mismatch_share", stat("mismatch_share")},
         {"words", r.words},
         {"dead_words", r.dead_words},
         {"dead_share", double(r.dead_words) / r.words},
         {"mean_distortion", r.mean_distortion},
         {"occupancy_entropy_bits", r.occupancy_entropy_bits},
         {"unused_word_share", r.unused_word_share},
         {"word_repeatability", r.word_repeatability},
         {"word_collision", r.word_collision},
         {"fv_depth", r.fv_depth},
         {"fv_repeatability", has_fv ? r.level_repeatability[r.fv_depth - 1] : 1.0},
         {"fv_collision", has_fv ? r.level_collision[r.fv_depth - 1] : 1.0},
         {"recall_at_1", r.recall_at_1},
         {"recall_at_5", r.recall_at_5},
         {"recall_at_10", r.recall_at_10},
         {"mrr", r.mrr},
         {"depths", depths}});
  }
  const hbrb::EvalResult empty;
  const hbrb::EvalResult& first = rows.empty() ? empty : rows[0].result;
  const nlohmann::json document = {{"vocabularies", vocabularies},
                                   {"true_pairs", first.true_pairs},
                                   {"random_pairs", first.random_pairs},
                                   {"queries", first.queries},
                                   {"database", first.database}};
  std::cout << document.dump(2) << "\n";
}

// The CSV file. Throws Error.
void WriteCsv(const std::vector<Row>& rows, const std::string& csv_path) {
  const int max_l = MaxDepth(rows);
  std::ofstream csv(csv_path);
  csv << "vocabulary,clusterer,L,clustering_seconds,clustering_cpu_seconds,total_train_seconds,"
         "peak_rss_bytes,words,"
         "dead_words,dead_share,mean_distortion,mismatch_share,occupancy_entropy_bits,"
         "unused_word_share,word_repeatability,word_collision,fv_depth,fv_repeatability,"
         "fv_collision,recall_at_1,recall_at_5,recall_at_10,mrr,true_pairs,random_pairs,"
         "queries,database";
  for (int d = 1; d <= max_l; ++d) csv << ",repeatability_depth" << d << ",collision_depth" << d;
  csv << "\n";
  for (const Row& row : rows) {
    const hbrb::EvalResult& r = row.result;
    const bool has_fv = r.fv_depth >= 1;
    auto raw = [&](const std::string& key) { return RawStat(row, key); };
    csv << row.name << "," << row.clusterer << "," << row.L << "," << raw("clustering_seconds")
        << "," << raw("clustering_cpu_seconds") << "," << raw("total_seconds") << ","
        << raw("peak_rss_bytes") << "," << r.words << "," << r.dead_words << ","
        << double(r.dead_words) / r.words << "," << r.mean_distortion << ","
        << raw("mismatch_share") << "," << r.occupancy_entropy_bits << "," << r.unused_word_share
        << "," << r.word_repeatability << "," << r.word_collision << "," << r.fv_depth << ","
        << (has_fv ? r.level_repeatability[r.fv_depth - 1] : 1.0) << ","
        << (has_fv ? r.level_collision[r.fv_depth - 1] : 1.0) << "," << r.recall_at_1 << ","
        << r.recall_at_5 << "," << r.recall_at_10 << "," << r.mrr << "," << r.true_pairs << ","
        << r.random_pairs << "," << r.queries << "," << r.database;
    for (int d = 1; d <= max_l; ++d) {
      if (d <= static_cast<int>(r.level_repeatability.size())) {
        csv << "," << r.level_repeatability[d - 1] << "," << r.level_collision[d - 1];
      } else {
        csv << ",,";
      }
    }
    csv << "\n";
  }
  if (!csv) throw hbrb::Error(hbrb::ErrorCode::kIo, csv_path + ": write failed");
  std::cerr << "wrote " << csv_path << "\n";
}

// One vocabulary of the --homographies form.
struct HomographyRow {
  std::string path;
  std::string name;
  hbrb::VocabularyPtr vocabulary;
  hbrb::HomographyEvalResult result;
};

// The column label of a level: the leaves, then L-1 and L-2.
std::string LevelLabel(int level) {
  return level == 0 ? std::string("leaves") : "L-" + std::to_string(level);
}

std::string Share(const std::optional<double>& value, int digits) {
  return value ? Fixed(*value, digits) : std::string("-");
}

void PrintAgreementRow(const std::string& sequence, const std::string& image,
                       const std::string& keypoints, const hbrb::WordAgreement& a) {
  std::cout << "| " << sequence << " | " << image << " | " << keypoints << " | " << a.true_pairs
            << " | " << a.random_pairs << " |";
  for (int level = 0; level < hbrb::kHomographyLevels; ++level) {
    std::cout << " " << Share(a.repeatability(level), 4) << " | " << Share(a.collision(level), 5)
              << " |";
  }
  std::cout << "\n";
}

// One markdown table per vocabulary: a row per image pair (1, k), per
// sequence and overall.
void PrintHomographyTables(const std::vector<HomographyRow>& rows,
                           const hbrb::HomographyEvalOptions& options) {
  for (const HomographyRow& row : rows) {
    std::cout << "## " << row.name << " (L " << row.result.L << ", " << row.vocabulary->num_words()
              << " words)\n\n"
              << "| sequence | image | keypoints | true pairs | random pairs |";
    for (int level = 0; level < hbrb::kHomographyLevels; ++level) {
      std::cout << " " << LevelLabel(level) << " rep | " << LevelLabel(level) << " coll |";
    }
    std::cout << "\n|---|---|---|---|---|";
    for (int level = 0; level < hbrb::kHomographyLevels; ++level) std::cout << "---|---|";
    std::cout << "\n";
    for (const hbrb::HomographySequenceResult& sequence : row.result.sequences) {
      for (const hbrb::HomographyViewResult& view : sequence.views) {
        PrintAgreementRow(
            sequence.name, "1-" + std::to_string(view.index),
            std::to_string(sequence.reference_keypoints) + "/" + std::to_string(view.keypoints),
            view.agreement);
      }
      PrintAgreementRow(sequence.name, "all", "-", sequence.total);
    }
    PrintAgreementRow("overall", "all", "-", row.result.total);
    std::cout << "\n";
  }
  std::cout << "rep: true correspondences (image 1 keypoints mapped by the homography, mutual "
               "nearest within "
            << options.match_radius << " px, sizes within a factor " << options.ScaleRatio()
            << ") whose descriptors reach the same node; coll: the same for random pairs.\n";
}

nlohmann::json AgreementJson(const hbrb::WordAgreement& a, int L) {
  nlohmann::json levels = nlohmann::json::array();
  for (int level = 0; level < a.levels; ++level) {
    const auto share = [](const std::optional<double>& v) {
      return v ? nlohmann::json(*v) : nlohmann::json();
    };
    levels.push_back({{"levels_up", level},
                      {"depth", L - level},
                      {"same_true", a.same_true[level]},
                      {"same_random", a.same_random[level]},
                      {"repeatability", share(a.repeatability(level))},
                      {"collision", share(a.collision(level))}});
  }
  return {{"true_pairs", a.true_pairs}, {"random_pairs", a.random_pairs}, {"levels", levels}};
}

void PrintHomographyJson(const std::vector<HomographyRow>& rows,
                         const hbrb::HomographyEvalOptions& options) {
  nlohmann::json vocabularies = nlohmann::json::array();
  for (const HomographyRow& row : rows) {
    const int L = row.result.L;
    nlohmann::json sequences = nlohmann::json::array();
    for (const hbrb::HomographySequenceResult& sequence : row.result.sequences) {
      nlohmann::json images = nlohmann::json::array();
      for (const hbrb::HomographyViewResult& view : sequence.views) {
        nlohmann::json image = AgreementJson(view.agreement, L);
        image["image"] = view.index;
        image["keypoints"] = view.keypoints;
        images.push_back(image);
      }
      sequences.push_back({{"sequence", sequence.name},
                           {"reference_keypoints", sequence.reference_keypoints},
                           {"images", images},
                           {"total", AgreementJson(sequence.total, L)}});
    }
    vocabularies.push_back({{"vocabulary", row.name},
                            {"file", row.path},
                            {"L", L},
                            {"words", row.vocabulary->num_words()},
                            {"sequences", sequences},
                            {"overall", AgreementJson(row.result.total, L)}});
  }
  const nlohmann::json document = {{"match_radius", options.match_radius},
                                   {"max_scale_ratio", options.ScaleRatio()},
                                   {"seed", options.seed},
                                   {"vocabularies", vocabularies}};
  std::cout << document.dump(2) << "\n";
}

// The CSV of the --homographies form: one line per vocabulary, sequence, image
// pair and level ("all" the sequence's pool, sequence "overall" every pair's).
void WriteHomographyCsv(const std::vector<HomographyRow>& rows, const std::string& csv_path) {
  std::ofstream csv(csv_path);
  csv << "vocabulary,sequence,image,levels_up,depth,true_pairs,same_true,repeatability,"
         "random_pairs,same_random,collision\n";
  auto write = [&](const HomographyRow& row, const std::string& sequence, const std::string& image,
                   const hbrb::WordAgreement& a) {
    for (int level = 0; level < a.levels; ++level) {
      const auto rep = a.repeatability(level);
      const auto coll = a.collision(level);
      csv << row.name << "," << sequence << "," << image << "," << level << ","
          << row.result.L - level << "," << a.true_pairs << "," << a.same_true[level] << ","
          << (rep ? std::to_string(*rep) : std::string()) << "," << a.random_pairs << ","
          << a.same_random[level] << "," << (coll ? std::to_string(*coll) : std::string()) << "\n";
    }
  };
  for (const HomographyRow& row : rows) {
    for (const hbrb::HomographySequenceResult& sequence : row.result.sequences) {
      for (const hbrb::HomographyViewResult& view : sequence.views) {
        write(row, sequence.name, std::to_string(view.index), view.agreement);
      }
      write(row, sequence.name, "all", sequence.total);
    }
    write(row, "overall", "all", row.result.total);
  }
  if (!csv) throw hbrb::Error(hbrb::ErrorCode::kIo, csv_path + ": write failed");
  std::cerr << "wrote " << csv_path << "\n";
}

// The --homographies form: every sequence folder and homography file, then
// every vocabulary, is read and checked before any extraction. Throws Error.
void RunHomographies(Args& args) {
  hbrb::HomographyEvalOptions& options = args.homography;
  options.orb = args.options.orb;
  options.threads = args.options.threads;
  options.seed = args.options.seed;
  options.random_pairs = args.options.random_pairs;
  options.Check();
  std::vector<hbrb::HomographySequence> sequences;
  for (const std::string& folder : args.homographies) {
    sequences.push_back(hbrb::ReadHomographySequence(folder));
  }
  std::vector<HomographyRow> rows;
  for (const std::string& path : args.vocabularies) {
    HomographyRow row;
    row.path = path;
    row.name = BaseName(path);
    row.vocabulary = hbrb::LoadVocabulary(path).vocabulary;
    rows.push_back(std::move(row));
  }
  std::size_t views = 0;
  for (const hbrb::HomographySequence& sequence : sequences) views += sequence.views.size();
  std::cerr << "extracting " << sequences.size() << " sequences (" << views + sequences.size()
            << " images)...\n";
  const std::vector<hbrb::HomographySequenceSet> sets =
      hbrb::PrepareHomographySets(sequences, options);
  for (HomographyRow& row : rows) row.result = hbrb::EvaluateHomographies(*row.vocabulary, sets);
  if (args.json) {
    PrintHomographyJson(rows, options);
  } else {
    PrintHomographyTables(rows, options);
  }
  WriteHomographyCsv(rows, args.csv);
}

}  // namespace

int main(int argc, char** argv) {
  if (argc >= 2 && std::string(argv[1]) == "loops") {
    return hbrb::tools::LoopEvalMain("hbrb_eval loops", argc, argv, 2);
  }
  Args args;
  CLI::App app(std::string(), "hbrb_eval");
  AddOptions(app, args);
  if (const int code = hbrb::tools::ParseCli(app, argc, argv); code >= 0) return code;
  try {
    args.options.orb.Check();
    args.homography.Check();  // What the flags' own checks do not cover.
  } catch (const hbrb::Error& e) {
    return hbrb::tools::CliUsageError(app, e.what());
  }
  if (args.images.empty() == args.homographies.empty()) {
    return hbrb::tools::CliUsageError(app, "give either --images or --homographies");
  }
  if (!args.homographies.empty() && (!args.distractors.empty() || args.limit > 0)) {
    return hbrb::tools::CliUsageError(app,
                                      "--distractors and --limit apply to --images, not to "
                                      "--homographies");
  }
  try {
    if (!args.homographies.empty()) {
      RunHomographies(args);
      return 0;
    }
    std::vector<std::string> images;
    std::vector<std::string> distractors;
    std::vector<Row> rows = LoadInputs(args, &images, &distractors);
    Evaluate(images, distractors, args.options, &rows);
    if (args.json) {
      PrintJson(rows);
    } else {
      PrintTables(rows);
    }
    WriteCsv(rows, args.csv);
    return 0;
  } catch (const hbrb::Error& e) {
    std::cerr << "hbrb_eval: " << hbrb::ErrorCodeName(e.code()) << ": " << e.what() << "\n";
    return 1;
  }
}
