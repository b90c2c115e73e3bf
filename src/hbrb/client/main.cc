// hbrb_client: the command line of the hbrb vocabulary service.
#include <unistd.h>

#include <CLI/CLI.hpp>
#include <algorithm>
#include <charconv>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <iostream>
#include <limits>
#include <map>
#include <memory>
#include <nlohmann/json.hpp>
#include <string>
#include <system_error>
#include <type_traits>
#include <vector>

#include "hbrb/client/client.h"
#include "hbrb/client/connection.h"
#include "hbrb/client/images.h"
#include "hbrb/features/orb_flags.h"
#include "hbrb/io/io.h"
#include "hbrb/loops/loop_detector.h"
#include "hbrb/rpc/convert.h"
#include "hbrb/train/train.h"
#include "hbrb/util/cli.h"
#include "hbrb/util/error.h"
#include "hbrb/util/image_list.h"

namespace {

using hbrb::client::Client;
using hbrb::client::ClientOptions;

using namespace hbrb::cli;  // NOLINT: the command-line plumbing of every program.

// A bad command line found after parsing: exit status 2.
struct UsageError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

// The format of an output file from its name; throws UsageError for a folder
// that cannot be written or an unknown extension.
hbrb::VocabularyFormat CheckedOutput(const std::string& out) {
  if (const std::string problem = OutputPathProblem(out); !problem.empty()) {
    throw UsageError("--out: " + problem);
  }
  try {
    return hbrb::FormatFromExtension(out);
  } catch (const hbrb::Error& e) {
    throw UsageError(std::string("--out: ") + e.what());
  }
}

// Everything the commands read from the command line.
struct Args {
  std::vector<std::string> images;      // transform IMAGE..., db add NAME IMAGE..., train --images.
  std::string image_a, image_b;         // score A B.
  std::string name;                     // db NAME.
  std::string image;                    // db query NAME IMAGE.
  hbrb::EntryId id = 0;                 // db erase NAME ID.
  std::size_t top = 10;                 // db query --top.
  hbrb::EntryId max_id = 0;             // db query --max-id.
  double min_score = 0;                 // db query --min-score.
  bool words = false;                   // transform --words.
  bool stream = false;                  // transform --stream.
  std::string job;                      // job/cancel/activate JOB, download --job.
  std::string out = "vocabulary.hbrb";  // train/download --out.
  int k = 10, L = 6;                    // train.
  std::string clusterer = "hbrb";       // train.
  std::uint64_t seed = 0;               // train.
  hbrb::OrbOptions extraction;          // ORB extraction of every command that reads images.
  bool activate = false, no_wait = false;  // train.
  std::string folder;                      // loops --images.
  std::string database;                    // loops --database.
  bool keep = false;                       // loops --keep.
  bool no_geometry = false;                // loops --no-geometry.
  hbrb::LoopDetectorOptions loops;         // loops.
  bool json = false;                       // --json: one JSON document on stdout.
};

using nlohmann::json;

// Prints a command's JSON document.
void PrintJson(const json& document) { std::cout << document.dump(2) << "\n"; }

std::string Hex(std::uint32_t value) {
  char text[16];
  std::snprintf(text, sizeof(text), "%08x", value);
  return text;
}

const char* Name(hbrb::JobState state) {
  switch (state) {
    case hbrb::JobState::kQueued:
      return "queued";
    case hbrb::JobState::kRunning:
      return "running";
    case hbrb::JobState::kSucceeded:
      return "succeeded";
    case hbrb::JobState::kFailed:
      return "failed";
    case hbrb::JobState::kCancelled:
      return "cancelled";
  }
  return "unknown";
}

json JobJson(const hbrb::TrainingJob& job) {
  json out = {{"id", job.id},          {"state", Name(job.state)}, {"progress", job.progress},
              {"stage", job.stage},    {"images", job.images},     {"descriptors", job.descriptors},
              {"k", job.options.k},    {"L", job.options.L},       {"active", job.active},
              {"message", job.message}};
  if (job.state == hbrb::JobState::kSucceeded) {
    out["words"] = job.num_words;
    out["checksum"] = Hex(job.vocabulary_checksum);
  }
  return out;
}

void PrintJob(const hbrb::TrainingJob& job) {
  std::cout << job.id << "  " << Name(job.state) << "  " << static_cast<int>(job.progress * 100)
            << "%  " << job.images << " images, " << job.descriptors
            << " descriptors, k=" << job.options.k << " L=" << job.options.L;
  if (job.state == hbrb::JobState::kSucceeded) {
    std::cout << ", " << job.num_words << " words, checksum " << Hex(job.vocabulary_checksum);
  }
  if (job.active) std::cout << "  [served]";
  if (!job.message.empty()) std::cout << "  " << job.message;
  std::cout << "\n";
}

void ProgressBar(const std::string& label, double fraction, const std::string& detail) {
  if (!isatty(STDERR_FILENO)) return;
  const int width = 30;
  const int filled = static_cast<int>(std::clamp(fraction, 0.0, 1.0) * width);
  std::fprintf(stderr, "\r%-10s [%s%s] %3d%% %-30s", label.c_str(),
               std::string(filled, '#').c_str(), std::string(width - filled, '.').c_str(),
               static_cast<int>(fraction * 100), detail.c_str());
  std::fflush(stderr);
}
void EndProgress() {
  if (isatty(STDERR_FILENO)) std::fprintf(stderr, "\n");
}

int RunInfo(Client& client, const Args& args) {
  const hbrb::VocabularyInfo info = client.Info();
  if (args.json) {
    PrintJson({{"source", info.source},
               {"format", hbrb::FormatName(info.source_format)},
               {"k", info.k},
               {"L", info.L},
               {"words", info.num_words},
               {"dead_words", info.dead_words},
               {"nodes", info.num_nodes},
               {"nodes_at_depth", info.nodes_at_depth},
               {"scoring", hbrb::ScoringName(info.scoring)},
               {"weighting", hbrb::WeightingName(info.weighting)},
               {"checksum", Hex(info.checksum)},
               {"memory_bytes", info.memory_bytes},
               {"server_version", info.server_version}});
    return 0;
  }
  std::cout << "source      " << info.source << "\n"
            << "k, L        " << info.k << ", " << info.L << "\n"
            << "words       " << info.num_words << " (" << info.dead_words << " of weight 0)\n"
            << "nodes       " << info.num_nodes << "\n"
            << "scoring     " << hbrb::ScoringName(info.scoring) << "\n"
            << "weighting   " << hbrb::WeightingName(info.weighting) << "\n"
            << "checksum    " << Hex(info.checksum) << "\n"
            << "memory      " << info.memory_bytes << " bytes\n"
            << "server      hbrb_server " << info.server_version << "\n";
  return 0;
}

int RunTransform(Client& client, const Args& args) {
  json images = json::array();
  hbrb::client::TransformSession session(client);
  for (const std::string& path : hbrb::ListImages(args.images)) {
    const std::vector<std::uint8_t> descriptors =
        hbrb::client::ImageDescriptors(path, args.extraction);
    const hbrb::client::TransformResult result =
        args.stream ? session.Transform(descriptors) : client.Transform(descriptors);
    if (args.json) {
      json bow = json::array();
      for (const hbrb::BowEntry& entry : result.bow) {
        bow.push_back({{"word", entry.word}, {"value", entry.value}});
      }
      images.push_back({{"image", path},
                        {"descriptors", descriptors.size() / 32},
                        {"words", result.bow.size()},
                        {"vocabulary", Hex(result.vocabulary_checksum)},
                        {"bow", bow}});
      continue;
    }
    std::cout << path << ": " << descriptors.size() / 32 << " descriptors, " << result.bow.size()
              << " words (vocabulary " << Hex(result.vocabulary_checksum) << ")\n";
    if (args.words) {
      for (const hbrb::BowEntry& entry : result.bow) {
        std::cout << "  " << entry.word << " " << entry.value << "\n";
      }
    }
  }
  session.Close();
  if (args.json) PrintJson({{"images", images}});
  return 0;
}

int RunScore(Client& client, const Args& args) {
  const double score =
      client.ScoreDescriptors(hbrb::client::ImageDescriptors(args.image_a, args.extraction),
                              hbrb::client::ImageDescriptors(args.image_b, args.extraction));
  if (args.json) {
    PrintJson({{"a", args.image_a}, {"b", args.image_b}, {"score", score}});
    return 0;
  }
  std::cout << score << "\n";
  return 0;
}

json DatabaseJson(const hbrb::DatabaseInfo& db) {
  return {{"name", db.name},
          {"entries", db.entries},
          {"next_entry_id", db.next_entry_id},
          {"vocabulary", Hex(db.vocabulary_checksum)},
          {"usable", db.usable}};
}

int RunDb(Client& client, const std::string& action, const Args& args, bool has_max_id) {
  const std::string& name = args.name;
  const bool as_json = args.json;
  if (action == "list") {
    std::vector<hbrb::UnavailableDatabase> unavailable;
    const auto databases = client.ListDatabases(&unavailable);
    if (as_json) {
      json usable = json::array();
      json broken = json::array();
      for (const auto& db : databases) usable.push_back(DatabaseJson(db));
      for (const auto& db : unavailable) broken.push_back({{"name", db.name}, {"error", db.error}});
      PrintJson({{"databases", usable}, {"unavailable", broken}});
      return 0;
    }
    for (const auto& db : databases) {
      std::cout << db.name << "  " << db.entries << " entries  vocabulary "
                << Hex(db.vocabulary_checksum) << (db.usable ? "" : "  (other vocabulary)") << "\n";
    }
    for (const auto& db : unavailable) {
      std::cout << db.name << "  UNAVAILABLE  " << db.error << "\n";
    }
  } else if (action == "create") {
    const auto db = client.CreateDatabase(name);
    if (as_json) {
      PrintJson({{"created", DatabaseJson(db)}});
    } else {
      std::cout << "created " << db.name << " (vocabulary " << Hex(db.vocabulary_checksum) << ")\n";
    }
  } else if (action == "drop") {
    client.DropDatabase(name);
    if (as_json) {
      PrintJson({{"dropped", name}});
    } else {
      std::cout << "dropped " << name << "\n";
    }
  } else if (action == "info") {
    const auto db = client.GetDatabase(name);
    if (as_json) {
      PrintJson(DatabaseJson(db));
    } else {
      std::cout << db.entries << "\n";
    }
  } else if (action == "add") {
    json added = json::array();
    const std::vector<std::string> paths = hbrb::ListImages(args.images);
    for (std::size_t i = 0; i < paths.size(); ++i) {
      const std::string& path = paths[i];
      hbrb::EntryMetadata metadata{static_cast<double>(i), path};
      const hbrb::EntryId id =
          client.AddEntry(name, hbrb::client::ImageDescriptors(path, args.extraction), metadata);
      if (as_json) {
        added.push_back({{"image", path}, {"entry", id}});
      } else {
        std::cout << id << "\n";
      }
    }
    if (as_json) PrintJson({{"database", name}, {"added", added}});
  } else if (action == "erase") {
    client.EraseEntry(name, args.id);
    if (as_json) {
      PrintJson({{"database", name}, {"erased", args.id}});
    } else {
      std::cout << "erased " << args.id << "\n";
    }
  } else if (action == "query") {
    hbrb::DatabaseQueryOptions options;
    options.max_results = args.top;
    if (has_max_id) options.max_id = args.max_id;
    options.min_score = args.min_score;
    json results = json::array();
    for (const auto& hit :
         client.Query(name, hbrb::client::ImageDescriptors(args.image, args.extraction), options,
                      /*with_metadata=*/true)) {
      if (as_json) {
        results.push_back({{"entry", hit.entry},
                           {"score", hit.score},
                           {"timestamp", hit.timestamp},
                           {"metadata", hit.metadata}});
      } else {
        std::cout << hit.entry << "  " << hit.score << "  " << hit.metadata << "\n";
      }
    }
    if (as_json) PrintJson({{"database", name}, {"image", args.image}, {"results", results}});
  }
  return 0;
}

// Downloads and writes the vocabulary; describes the file written.
json SaveDownload(Client& client, const std::string& job_id, const std::string& out,
                  hbrb::VocabularyFormat format, bool quiet) {
  // The server sends the formats it writes itself; the others (and gzip) are
  // converted here from the native file.
  const bool server_writes = format == hbrb::VocabularyFormat::kNative ||
                             format == hbrb::VocabularyFormat::kOrbSlamText ||
                             format == hbrb::VocabularyFormat::kOrbSlamBinary;
  std::vector<std::uint8_t> file;
  if (server_writes && !hbrb::IsGzipPath(out)) {
    file = client.DownloadVocabulary(job_id, format);
  } else {
    const std::vector<std::uint8_t> native =
        client.DownloadVocabulary(job_id, hbrb::VocabularyFormat::kNative);
    const hbrb::VocabularyPtr vocabulary =
        hbrb::ParseVocabulary(native.data(), native.size(), "job " + job_id).vocabulary;
    file = hbrb::SerializeVocabulary(*vocabulary, format, hbrb::IsGzipPath(out));
  }
  hbrb::WriteFileAtomically(out, file.data(), file.size(), hbrb::FileAccess::kUmask);
  const hbrb::LoadedVocabulary written = hbrb::ParseVocabulary(file.data(), file.size(), out);
  char identity[16];
  std::snprintf(identity, sizeof(identity), "%08x", written.vocabulary->checksum());
  if (!quiet) {
    std::cout << "wrote " << out << " (" << file.size() << " bytes, " << hbrb::FormatName(format)
              << (hbrb::IsGzipPath(out) ? ", gzip" : "") << ", identity " << identity << ")\n";
  }
  return {{"out", out},
          {"bytes", file.size()},
          {"format", hbrb::FormatName(format)},
          {"gzip", hbrb::IsGzipPath(out)},
          {"identity", identity}};
}

int RunTrain(Client& client, const Args& args) {
  // The options and the output are checked before the extraction.
  const hbrb::VocabularyFormat format = CheckedOutput(args.out);
  hbrb::TrainingJobOptions options;
  options.k = args.k;
  options.L = args.L;
  options.clusterer = hbrb::ParseClusterer(args.clusterer);
  options.seed = args.seed;
  hbrb::TrainOptions check;
  check.k = options.k;
  check.L = options.L;
  check.clusterer = *options.clusterer;
  check.seed = options.seed;
  try {
    check.Check();
  } catch (const hbrb::Error& e) {
    throw UsageError(e.what());
  }
  const std::vector<std::string> paths = hbrb::ListImages(args.images);

  std::vector<std::vector<std::uint8_t>> images;
  std::size_t descriptors = 0;
  for (std::size_t i = 0; i < paths.size(); ++i) {
    ProgressBar("extract", static_cast<double>(i + 1) / static_cast<double>(paths.size()),
                std::to_string(i + 1) + "/" + std::to_string(paths.size()) + " images");
    try {
      images.push_back(hbrb::client::ImageDescriptors(paths[i], args.extraction));
      descriptors += images.back().size() / 32;
    } catch (const hbrb::Error& e) {
      EndProgress();
      std::cerr << "skipping " << e.what() << "\n";
    }
  }
  EndProgress();
  std::cerr << "extracted " << descriptors << " descriptors from " << images.size() << " images\n";

  const std::string job_id = client.UploadTraining(options, images, [&](std::size_t sent) {
    ProgressBar("upload", static_cast<double>(sent) / static_cast<double>(images.size()),
                std::to_string(sent) + "/" + std::to_string(images.size()) + " images");
  });
  EndProgress();
  if (args.json && args.no_wait) {
    PrintJson({{"job", job_id}});
    return 0;
  }
  if (!args.json) std::cout << "job " << job_id << "\n";
  if (args.no_wait) return 0;

  const hbrb::TrainingJob final_status = client.WatchJob(
      job_id, [](const hbrb::TrainingJob& s) { ProgressBar("train", s.progress, s.stage); });
  EndProgress();
  json document = {{"job", JobJson(final_status)}};
  if (!args.json) PrintJob(final_status);
  if (final_status.state != hbrb::JobState::kSucceeded) {
    if (args.json) PrintJson(document);
    return 1;
  }
  document["file"] = SaveDownload(client, job_id, args.out, format, args.json);
  if (args.activate) {
    const auto info = client.ActivateVocabulary(job_id);
    document["serving"] = Hex(info.checksum);
    if (!args.json) std::cout << "now serving " << Hex(info.checksum) << "\n";
  }
  if (args.json) PrintJson(document);
  return 0;
}

// The frames of `folder` for loop detection: a dataset folder's images/
// subfolder when it has one (its other files, such as ground_truth.bmp, are
// not frames), otherwise the folder's images. Fewer than two frames is an
// error (exit 5, a local file problem) naming what was found where.
std::vector<std::string> LoopFrames(const std::string& folder) {
  const std::filesystem::path frames = std::filesystem::path(folder) / "images";
  std::error_code error;
  const std::string source =
      std::filesystem::is_directory(frames, error) ? frames.string() : folder;
  const std::vector<std::string> paths = hbrb::ListImages({source});
  if (paths.size() < 2) {
    std::string found;
    for (const std::string& path : paths) {
      found += (found.empty() ? "" : ", ") + std::filesystem::path(path).filename().string();
    }
    throw hbrb::Error(hbrb::ErrorCode::kInvalidArgument,
                      "loops --images: found " + std::to_string(paths.size()) + " image (" + found +
                          ") in " + source +
                          "; loop detection needs at least two frames (a folder of frames, or "
                          "a dataset folder with its frames in images/)");
  }
  return paths;
}

int RunLoops(Client& client, const Args& args) {
  hbrb::LoopDetectorOptions options = args.loops;
  if (args.no_geometry) options.verify_geometry = false;
  // Options the server would refuse (exit 1) are refused before the work.
  try {
    options.Check();
  } catch (const hbrb::Error& e) {
    std::cerr << "hbrb_client: " << e.what() << "\n";
    return 1;
  }
  const std::vector<std::string> paths = LoopFrames(args.folder);
  const std::string db =
      args.database.empty() ? "loops-" + std::to_string(::getpid()) : args.database;
  bool created = false;
  try {
    client.GetDatabase(db);
  } catch (const hbrb::client::RpcError& e) {
    if (e.status_code() != grpc::StatusCode::NOT_FOUND) throw;
    client.CreateDatabase(db);
    created = true;
  }
  const auto name_of = [](const std::string& path) {
    return std::filesystem::path(path).filename().string();
  };
  std::map<hbrb::EntryId, std::string> image_of_entry;
  std::map<hbrb::LoopStatus, std::size_t> statuses;
  json loops = json::array();
  try {
    for (std::size_t i = 0; i < paths.size(); ++i) {
      hbrb::Frame frame = hbrb::client::ImageFrame(paths[i], args.extraction);
      frame.timestamp = static_cast<double>(i);
      const hbrb::LoopResult result = client.DetectLoop(db, frame, /*add=*/true, options);
      image_of_entry[result.query_id] = name_of(paths[i]);
      ++statuses[result.status];
      if (!result.detected()) continue;
      const auto matched = image_of_entry.find(result.match);
      const std::string match_name = matched != image_of_entry.end()
                                         ? matched->second
                                         : "entry " + std::to_string(result.match);
      if (args.json) {
        loops.push_back({{"frame", name_of(paths[i])},
                         {"entry", result.query_id},
                         {"match", match_name},
                         {"match_entry", result.match},
                         {"score", result.score},
                         {"normalized_score", result.normalized_score},
                         {"inliers", result.inliers},
                         {"matches", result.matches}});
        continue;
      }
      char text[160];
      std::snprintf(text, sizeof(text), "  score %.4f  normalised %.3f  inliers %zu/%zu",
                    result.score, result.normalized_score, result.inliers, result.matches);
      std::cout << name_of(paths[i]) << " -> " << match_name << text << "\n";
    }
  } catch (...) {
    if (created && !args.keep) client.DropDatabase(db);
    throw;
  }
  constexpr hbrb::LoopStatus kStatuses[] = {
      hbrb::LoopStatus::kLoop, hbrb::LoopStatus::kTooEarly, hbrb::LoopStatus::kNoCandidate,
      hbrb::LoopStatus::kNotConsistent, hbrb::LoopStatus::kFailedGeometry};
  if (args.json) {
    json counts = json::object();
    for (hbrb::LoopStatus status : kStatuses) {
      counts[hbrb::LoopStatusName(status)] = statuses[status];
    }
    PrintJson({{"database", db}, {"frames", paths.size()}, {"loops", loops}, {"statuses", counts}});
  } else {
    std::cout << statuses[hbrb::LoopStatus::kLoop] << " loops in " << paths.size() << " frames:";
    for (hbrb::LoopStatus status : kStatuses) {
      std::cout << " " << hbrb::LoopStatusName(status) << " " << statuses[status];
    }
    std::cout << "\n";
  }
  if (created && !args.keep) {
    client.DropDatabase(db);
  } else {
    std::cerr << "kept database " << db << "\n";
  }
  return 0;
}

constexpr char kDescription[] =
    "The command-line client of hbrb_server. Global options may come before or after the\n"
    "command.";

constexpr char kFooter[] =
    "Run 'hbrb_client COMMAND --help' for a command's arguments.\n"
    "Exit codes: 0 success, 1 the server refused the request, 2 usage error,\n"
    "3 server unreachable or too slow, 4 not authorised, 5 a local file problem.";

// ClientOptions' durations as the whole milliseconds the command line gives.
struct Milliseconds {
  long long deadline;
  long long retry_backoff;
  long long max_reconnect_backoff;

  explicit Milliseconds(const ClientOptions& options)
      : deadline(options.deadline.count()),
        retry_backoff(options.retry_backoff.count()),
        max_reconnect_backoff(options.max_reconnect_backoff.count()) {}
  void ApplyTo(ClientOptions& options) const {
    options.deadline = std::chrono::milliseconds(deadline);
    options.retry_backoff = std::chrono::milliseconds(retry_backoff);
    options.max_reconnect_backoff = std::chrono::milliseconds(max_reconnect_backoff);
  }
};

// The whole command line: global options and every command.
void AddCommands(CLI::App& app, ClientOptions& options, Milliseconds& ms, Args& args) {
  app.formatter(std::make_shared<UsageFormatter>(
      "usage: hbrb_client [global options] COMMAND [arguments] [global options]"));
  app.description(kDescription);
  app.footer(kFooter);
  app.set_version_flag("--version", std::string("hbrb_client ") + HBRB_VERSION);
  app.fallthrough();  // Global options after the command, inherited by every command.
  app.require_subcommand(1);
  const std::string global = "Global options";
  app.add_option("--server", options.server,
                 "server address HOST:PORT; several (IP:PORT,IP:PORT) or dns:///NAME:PORT\n"
                 "balance calls round-robin")
      ->capture_default_str()
      ->group(global);
  app.add_option("--database-server", options.database_server,
                 "place and keyframe database calls go here (default: --server)")
      ->group(global);
  app.add_option("--training-server", options.training_server,
                 "training calls go here (default: --server)")
      ->group(global);
  app.add_option("--shard", options.shards,
                 "a shard's own address (repeat): db list asks every shard")
      ->group(global);
  app.add_option("--expect-vocabulary", options.expected_vocabulary,
                 "checksum (8 hex digits) every call expects: a server serving another\n"
                 "refuses the call (exit 1)")
      ->group(global);
  app.add_flag("--wait-for-ready", options.wait_for_ready,
               "wait (up to --deadline-ms) for a server not reachable yet")
      ->group(global);
  AddNumber(app, "--max-attempts", options.max_attempts,
            "tries of a call that may be repeated, when the server is unavailable", 1, 5)
      ->group(global);
  AddNumber(app, "--retry-backoff-ms", ms.retry_backoff,
            "longest wait before the first retry (jittered), doubled each retry", 0LL, 60000LL)
      ->group(global);
  AddNumber(app, "--max-reconnect-backoff-ms", ms.max_reconnect_backoff,
            "longest wait between tries to reach a server that cannot be reached", 1LL, 120000LL)
      ->group(global);
  app.add_option("--token", options.token, "bearer token")->envname("HBRB_TOKEN")->group(global);
  app.add_flag("--tls", options.tls, "connect over TLS")->group(global);
  app.add_option("--tls-ca", options.tls_ca, "PEM CA to verify the server (implies --tls)")
      ->group(global);
  app.add_option("--tls-cert", options.tls_cert, "PEM client certificate for mTLS (implies --tls)")
      ->group(global);
  app.add_option("--tls-key", options.tls_key, "PEM key of --tls-cert")->group(global);
  app.add_option("--tls-server-name", options.tls_server_name,
                 "name to verify in the server certificate")
      ->group(global);
  AddNumber(app, "--deadline-ms", ms.deadline, "per-call deadline", 1LL, 1LL << 40)->group(global);
  app.add_flag("--json", args.json, "print one JSON document (enum names as in the text output)")
      ->group(global);

  app.add_subcommand("info", "describe the served vocabulary");
  app.add_subcommand("health", "exit 0 when the server reports SERVING");
  CLI::App* transform = app.add_subcommand("transform", "bag-of-words vector of each image");
  transform->add_option("IMAGE", args.images, "images, folders or list files")->required();
  transform->add_flag("--words", args.words, "print every word and its value");
  transform->add_flag("--stream", args.stream,
                      "send the images as messages of one TransformStream (no per-call setup;\n"
                      "--deadline-ms bounds each answer; a stream a server restart ends is\n"
                      "opened again once)");
  CLI::App* score = app.add_subcommand("score", "similarity of two images");
  score->add_option("A", args.image_a, "first image")->required();
  score->add_option("B", args.image_b, "second image")->required();

  CLI::App* db = app.add_subcommand("db", "place databases");
  db->require_subcommand(1);
  db->add_subcommand("create", "create a place database")
      ->add_option("NAME", args.name, "database")
      ->required();
  db->add_subcommand("drop", "drop a database (admin)")
      ->add_option("NAME", args.name, "database")
      ->required();
  db->add_subcommand("list", "list databases");
  db->add_subcommand("info", "print a database's entry count")
      ->add_option("NAME", args.name, "database")
      ->required();
  CLI::App* add = db->add_subcommand("add", "add images; prints one entry id per image");
  add->add_option("NAME", args.name, "database")->required();
  add->add_option("IMAGE", args.images, "images, folders or list files")->required();
  CLI::App* erase = db->add_subcommand("erase", "erase an entry");
  erase->add_option("NAME", args.name, "database")->required();
  erase->add_option("ID", args.id, "entry id")
      ->required()
      ->transform(DecimalInteger(/*is_unsigned=*/true));
  CLI::App* query = db->add_subcommand("query", "the entries most like an image");
  query->add_option("NAME", args.name, "database")->required();
  query->add_option("IMAGE", args.image, "image")->required();
  AddNumber(*query, "--top", args.top, "results", std::size_t{0}, std::size_t{1} << 30);
  AddNumber(*query, "--max-id", args.max_id, "only entries with a lower id", hbrb::EntryId{0},
            std::numeric_limits<hbrb::EntryId>::max());
  AddReal(*query, "--min-score", args.min_score, "least score");

  CLI::App* train =
      app.add_subcommand("train", "extract ORB locally, upload, watch training, download");
  train->add_option("--images", args.images, "image folders or list files")->required();
  AddNumber(*train, "--k", args.k, "branching factor", hbrb::kTrainMinK, hbrb::kTrainMaxK);
  AddNumber(*train, "--L", args.L, "depth", hbrb::kTrainMinL, hbrb::kTrainMaxL);
  train->add_option("--clusterer", args.clusterer, "clustering algorithm")
      ->check(CLI::IsMember({"hbrb", "kmajority", "local-brb", "consistent"}))
      ->capture_default_str();
  AddNumber(*train, "--seed", args.seed, "random seed", std::uint64_t{0},
            std::numeric_limits<std::uint64_t>::max());
  train
      ->add_option("--out", args.out,
                   std::string("vocabulary file: ") + hbrb::WritableFormatsHelp())
      ->capture_default_str();
  train->add_flag("--activate", args.activate, "serve the new vocabulary");
  train->add_flag("--no-wait", args.no_wait, "print the job id and return");

  app.add_subcommand("jobs", "list training jobs");
  for (const auto& [command, what] :
       {std::pair{"job", "print a training job"}, std::pair{"cancel", "cancel a training job"},
        std::pair{"activate", "serve the vocabulary of a finished training job"}}) {
    app.add_subcommand(command, what)->add_option("JOB", args.job, "job id")->required();
  }
  CLI::App* download = app.add_subcommand("download", "download a vocabulary");
  download->add_option("--job", args.job, "job (default: the served vocabulary)");
  download->add_option("--out", args.out, std::string("file: ") + hbrb::WritableFormatsHelp())
      ->required();

  CLI::App* loops = app.add_subcommand(
      "loops",
      "loop detection on the server (DetectLoop), one call per image in order, each\n"
      "frame added to the database; prints every verified loop and a count of each status");
  hbrb::LoopDetectorOptions& detector = args.loops;
  loops
      ->add_option("--images", args.folder,
                   "frame folder, or a dataset folder with its frames in images/")
      ->required();
  loops->add_option("--database", args.database,
                    "database (default loops-PID, created when absent), dropped at the end\n"
                    "unless --keep or it existed before");
  loops->add_flag("--keep", args.keep, "keep the database");
  AddNumber(*loops, "--exclude", detector.recent_exclusion, "recent frames never matched",
            std::size_t{0}, std::size_t{1} << 30);
  AddReal(*loops, "--alpha", detector.min_normalized_score, "least normalised score");
  AddNumber(*loops, "--consistency", detector.temporal_consistency, "consistent queries needed", 0,
            1 << 20);
  AddNumber(*loops, "--min-inliers", detector.geometry.min_inliers, "RANSAC inliers needed",
            std::size_t{0}, std::size_t{1} << 30);
  loops->add_flag("--no-geometry", args.no_geometry, "no geometric check");
  AddNumber(*loops, "--max-results", detector.max_results, "database results per query",
            std::size_t{0}, std::size_t{1} << 30);
  for (CLI::App* command : {transform, score, add, query, train, loops}) {
    hbrb::cli::AddOrbFlags(*command, args.extraction);
  }
}

int Dispatch(Client& client, const CLI::App& app, const Args& args) {
  const CLI::App* command = app.get_subcommands().at(0);
  const std::string& name = command->get_name();
  if (name == "info") return RunInfo(client, args);
  if (name == "health") {
    const bool healthy = client.Healthy();
    const char* status = healthy ? "SERVING" : "NOT_SERVING";
    if (args.json) {
      PrintJson({{"status", status}});
    } else {
      std::cout << status << "\n";
    }
    return healthy ? 0 : 1;
  }
  if (name == "transform") return RunTransform(client, args);
  if (name == "score") return RunScore(client, args);
  if (name == "db") {
    const CLI::App* action = command->get_subcommands().at(0);
    const bool has_max_id = action->get_name() == "query" && action->count("--max-id") > 0;
    return RunDb(client, action->get_name(), args, has_max_id);
  }
  if (name == "train") return RunTrain(client, args);
  if (name == "loops") return RunLoops(client, args);
  auto print_job = [&](const hbrb::TrainingJob& job) {
    if (args.json) {
      PrintJson(JobJson(job));
    } else {
      PrintJob(job);
    }
  };
  if (name == "jobs") {
    const auto jobs = client.ListJobs();
    if (args.json) {
      json list = json::array();
      for (const auto& job : jobs) list.push_back(JobJson(job));
      PrintJson({{"jobs", list}});
    } else {
      for (const auto& job : jobs) PrintJob(job);
    }
    return 0;
  }
  if (name == "job") print_job(client.GetJob(args.job));
  if (name == "cancel") print_job(client.CancelJob(args.job));
  if (name == "activate") {
    const std::string serving = Hex(client.ActivateVocabulary(args.job).checksum);
    if (args.json) {
      PrintJson({{"job", args.job}, {"serving", serving}});
    } else {
      std::cout << "now serving " << serving << "\n";
    }
  }
  if (name == "download") {
    const json file = SaveDownload(client, args.job, args.out, CheckedOutput(args.out), args.json);
    if (args.json) PrintJson(file);
  }
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  ClientOptions options;
  Milliseconds ms(options);
  Args args;
  CLI::App app(std::string(), "hbrb_client");
  AddCommands(app, options, ms, args);
  if (const int code = ParseCli(app, argc, argv); code >= 0) return code;
  ms.ApplyTo(options);
  if (!options.tls_ca.empty() || !options.tls_cert.empty() || !options.tls_key.empty()) {
    options.tls = true;
  }
  try {
    options.Check();
    args.extraction.Check();
  } catch (const hbrb::Error& e) {
    return CliUsageError(app, e.what());
  }
  try {
    Client client(options);
    return Dispatch(client, app, args);
  } catch (const UsageError& e) {
    return CliUsageError(app, e.what());
  } catch (const hbrb::client::RpcError& e) {
    std::cerr << "hbrb_client: " << e.what() << "\n";
    switch (e.status_code()) {
      case grpc::StatusCode::UNAVAILABLE:
        std::cerr << "is hbrb_server running at " << options.server << "? (--server HOST:PORT)\n";
        return 3;
      case grpc::StatusCode::DEADLINE_EXCEEDED:
        std::cerr << "the server did not answer in time (--deadline-ms)\n";
        return 3;
      case grpc::StatusCode::UNAUTHENTICATED:
        std::cerr << "pass a token with --token or $HBRB_TOKEN\n";
        return 4;
      case grpc::StatusCode::PERMISSION_DENIED:
        return 4;
      default:
        return 1;
    }
  } catch (const hbrb::client::VocabularyChangedError& e) {
    std::cerr << "hbrb_client: " << e.what() << "\n";
    return 1;  // The server refused: it serves another vocabulary.
  } catch (const hbrb::Error& e) {
    std::cerr << "hbrb_client: " << e.what() << "\n";
    return 5;
  }
}
