// hbrb_client: the command line of the hbrb vocabulary service.
#include <unistd.h>

#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <iostream>
#include <map>
#include <string>
#include <vector>

#include "hbrb/client/client.h"
#include "hbrb/client/images.h"
#include "hbrb/io/io.h"
#include "hbrb/loops/loop_detector.h"
#include "hbrb/rpc/convert.h"
#include "hbrb/util/error.h"
#include "hbrb/util/image_list.h"

namespace {

using hbrb::client::Client;
using hbrb::client::ClientOptions;

constexpr const char* kUsage = R"(Usage: hbrb_client [global options] COMMAND [arguments]

Commands:
  info                          describe the served vocabulary
  health                        exit 0 when the server reports SERVING
  transform IMAGE... [--words]  bag-of-words vector of each image
  score A B                     similarity of two images
  db create NAME                create a place database
  db drop NAME                  drop a database (admin)
  db list                       list databases
  db info NAME                  print a database's entry count
  db add NAME IMAGE...          add images; prints one entry id per image
  db erase NAME ID              erase an entry
  db query NAME IMAGE [--top N] [--max-id ID] [--min-score S]
  train --images DIR... [--k 10] [--L 6] [--clusterer hbrb|kmajority|local-brb|consistent]
        [--seed N] [--max-features 1000] [--out FILE] [--activate] [--no-wait]
                                extract ORB locally, upload, watch, download
  jobs                          list training jobs
  job JOB | cancel JOB | activate JOB
  download [--job JOB] --out FILE   download a vocabulary (format from the extension:
                                .txt ORB-SLAM text, .bin ORB-SLAM binary, else native)
  loops --images DIR [--database NAME] [--keep] [--exclude 20] [--alpha 0.3]
        [--consistency 3] [--min-inliers 12] [--no-geometry] [--max-results 50]
        [--max-features 1000]
                                loop detection on the server (DetectLoop), one call per
                                image in order, each frame added to the database; prints
                                every verified loop and a count of each status. --exclude:
                                recent frames never matched; --alpha: least normalised
                                score; --consistency: consistent queries needed; the
                                database (default loops-PID, created when absent) is
                                dropped at the end unless --keep or it existed before

Global options:
  --server HOST:PORT   server address (default 127.0.0.1:50051)
  --token TOKEN        bearer token (default: $HBRB_TOKEN)
  --tls                connect over TLS
  --tls-ca FILE        PEM CA to verify the server (implies --tls)
  --tls-cert FILE      PEM client certificate for mTLS (implies --tls)
  --tls-key FILE       PEM key of --tls-cert
  --tls-server-name N  name to verify in the server certificate
  --deadline-ms N      per-call deadline (default 30000)

Exit codes: 0 success, 1 the server refused the request, 2 usage error,
3 server unreachable or too slow, 4 not authorised, 5 a local file problem.
)";

struct UsageError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

// Positional arguments and --flag [value] options of one command.
struct Arguments {
  std::vector<std::string> positional;
  std::multimap<std::string, std::string> flags;

  bool Has(const std::string& flag) const { return flags.count(flag) > 0; }
  std::string Get(const std::string& flag, const std::string& fallback) const {
    auto it = flags.find(flag);
    return it == flags.end() ? fallback : it->second;
  }
  std::vector<std::string> All(const std::string& flag) const {
    std::vector<std::string> values;
    for (auto [it, end] = flags.equal_range(flag); it != end; ++it) values.push_back(it->second);
    return values;
  }
  long Number(const std::string& flag, long fallback) const {
    const std::string value = Get(flag, "");
    if (value.empty()) return fallback;
    try {
      std::size_t used = 0;
      const long parsed = std::stol(value, &used);
      if (used == value.size() && parsed >= 0) return parsed;
    } catch (const std::exception&) {
    }
    throw UsageError(flag + " expects a non-negative integer, got '" + value + "'");
  }
  double Real(const std::string& flag, double fallback) const {
    const std::string value = Get(flag, "");
    if (value.empty()) return fallback;
    try {
      return std::stod(value);
    } catch (const std::exception&) {
      throw UsageError(flag + " expects a number, got '" + value + "'");
    }
  }
};

// Flags that take no value.
bool IsSwitch(const std::string& flag) {
  return flag == "--words" || flag == "--activate" || flag == "--no-wait" || flag == "--keep" ||
         flag == "--no-geometry" || flag == "--tls";
}

Arguments Parse(const std::vector<std::string>& args, std::size_t from) {
  Arguments parsed;
  for (std::size_t i = from; i < args.size(); ++i) {
    const std::string& arg = args[i];
    if (arg.rfind("--", 0) == 0) {
      if (IsSwitch(arg)) {
        parsed.flags.emplace(arg, "1");
      } else if (i + 1 < args.size()) {
        parsed.flags.emplace(arg, args[++i]);
        // --images takes several folders.
        while (arg == "--images" && i + 1 < args.size() && args[i + 1].rfind("--", 0) != 0) {
          parsed.flags.emplace(arg, args[++i]);
        }
      } else {
        throw UsageError(arg + " needs a value");
      }
    } else {
      parsed.positional.push_back(arg);
    }
  }
  return parsed;
}

void Need(const Arguments& args, std::size_t count, const char* what) {
  if (args.positional.size() < count) throw UsageError(std::string("usage: ") + what);
}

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

int RunInfo(Client& client) {
  const hbrb::VocabularyInfo info = client.Info();
  std::cout << "source      " << info.source << "\n"
            << "k, L        " << info.k << ", " << info.L << "\n"
            << "words       " << info.num_words << " (" << info.dead_words << " of weight 0)\n"
            << "nodes       " << info.num_nodes << "\n"
            << "scoring     " << hbrb::proto::ScoringName(info.scoring) << "\n"
            << "weighting   " << hbrb::proto::WeightingName(info.weighting) << "\n"
            << "checksum    " << Hex(info.checksum) << "\n"
            << "memory      " << info.memory_bytes << " bytes\n"
            << "server      hbrb_server " << info.server_version << "\n";
  return 0;
}

int RunTransform(Client& client, const Arguments& args) {
  Need(args, 1, "hbrb_client transform IMAGE... [--words]");
  for (const std::string& path : args.positional) {
    const std::vector<std::uint8_t> descriptors = hbrb::client::ImageDescriptors(path);
    const hbrb::client::TransformResult result = client.Transform(descriptors);
    std::cout << path << ": " << descriptors.size() / 32 << " descriptors, " << result.bow.size()
              << " words (vocabulary " << Hex(result.vocabulary_checksum) << ")\n";
    if (args.Has("--words")) {
      for (const hbrb::BowEntry& entry : result.bow) {
        std::cout << "  " << entry.word << " " << entry.value << "\n";
      }
    }
  }
  return 0;
}

int RunScore(Client& client, const Arguments& args) {
  Need(args, 2, "hbrb_client score IMAGE_A IMAGE_B");
  const double score = client.ScoreDescriptors(hbrb::client::ImageDescriptors(args.positional[0]),
                                               hbrb::client::ImageDescriptors(args.positional[1]));
  std::cout << score << "\n";
  return 0;
}

int RunDb(Client& client, const Arguments& args) {
  Need(args, 1, "hbrb_client db create|drop|list|info|add|erase|query ...");
  const std::string& action = args.positional[0];
  if (action == "list") {
    std::vector<hbrb::UnavailableDatabase> unavailable;
    for (const auto& db : client.ListDatabases(&unavailable)) {
      std::cout << db.name << "  " << db.entries << " entries  vocabulary "
                << Hex(db.vocabulary_checksum) << (db.usable ? "" : "  (other vocabulary)") << "\n";
    }
    for (const auto& db : unavailable) {
      std::cout << db.name << "  UNAVAILABLE  " << db.error << "\n";
    }
    return 0;
  }
  Need(args, 2, "hbrb_client db <action> NAME ...");
  const std::string& name = args.positional[1];
  if (action == "create") {
    const auto db = client.CreateDatabase(name);
    std::cout << "created " << db.name << " (vocabulary " << Hex(db.vocabulary_checksum) << ")\n";
  } else if (action == "drop") {
    client.DropDatabase(name);
    std::cout << "dropped " << name << "\n";
  } else if (action == "info") {
    const auto db = client.GetDatabase(name);
    std::cout << db.entries << "\n";
  } else if (action == "add") {
    Need(args, 3, "hbrb_client db add NAME IMAGE...");
    for (std::size_t i = 2; i < args.positional.size(); ++i) {
      const std::string& path = args.positional[i];
      hbrb::EntryMetadata metadata{static_cast<double>(i - 2), path};
      std::cout << client.AddEntry(name, hbrb::client::ImageDescriptors(path), metadata) << "\n";
    }
  } else if (action == "erase") {
    Need(args, 3, "hbrb_client db erase NAME ID");
    Arguments id_flag;
    id_flag.flags.emplace("id", args.positional[2]);
    client.EraseEntry(name, static_cast<hbrb::EntryId>(id_flag.Number("id", 0)));
    std::cout << "erased " << args.positional[2] << "\n";
  } else if (action == "query") {
    Need(args, 3, "hbrb_client db query NAME IMAGE [--top N]");
    hbrb::DatabaseQueryOptions options;
    options.max_results = static_cast<std::size_t>(args.Number("--top", 10));
    if (args.Has("--max-id"))
      options.max_id = static_cast<hbrb::EntryId>(args.Number("--max-id", 0));
    options.min_score = args.Real("--min-score", 0);
    for (const auto& hit : client.Query(name, hbrb::client::ImageDescriptors(args.positional[2]),
                                        options, /*with_metadata=*/true)) {
      std::cout << hit.entry << "  " << hit.score << "  " << hit.metadata << "\n";
    }
  } else {
    throw UsageError("unknown db action '" + action + "'");
  }
  return 0;
}

hbrb::Clusterer ParseClusterer(const std::string& name) {
  if (name == "hbrb") return hbrb::Clusterer::kHbrb;
  if (name == "kmajority") return hbrb::Clusterer::kKMajority;
  if (name == "local-brb") return hbrb::Clusterer::kLocalBrb;
  if (name == "consistent") return hbrb::Clusterer::kConsistent;
  throw UsageError("--clusterer must be hbrb, kmajority, local-brb or consistent");
}

void SaveDownload(Client& client, const std::string& job_id, const std::string& out) {
  const hbrb::VocabularyFormat format = hbrb::FormatFromExtension(out);
  const std::vector<std::uint8_t> file = client.DownloadVocabulary(job_id, format);
  hbrb::WriteFileAtomically(out, file.data(), file.size());
  std::cout << "wrote " << out << " (" << file.size() << " bytes, " << hbrb::FormatName(format)
            << ")\n";
}

int RunTrain(Client& client, const Arguments& args) {
  const std::vector<std::string> folders = args.All("--images");
  if (folders.empty()) throw UsageError("usage: hbrb_client train --images DIR... [options]");
  hbrb::TrainingJobOptions options;
  options.k = static_cast<int>(args.Number("--k", 10));
  options.L = static_cast<int>(args.Number("--L", 6));
  options.clusterer = ParseClusterer(args.Get("--clusterer", "hbrb"));
  options.seed = static_cast<std::uint64_t>(args.Number("--seed", 0));
  const int max_features = static_cast<int>(args.Number("--max-features", 1000));

  const std::vector<std::string> paths = hbrb::ListImages(folders);
  std::vector<std::vector<std::uint8_t>> images;
  std::size_t descriptors = 0;
  for (std::size_t i = 0; i < paths.size(); ++i) {
    ProgressBar("extract", static_cast<double>(i + 1) / static_cast<double>(paths.size()),
                std::to_string(i + 1) + "/" + std::to_string(paths.size()) + " images");
    try {
      images.push_back(hbrb::client::ImageDescriptors(paths[i], max_features));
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
  std::cout << "job " << job_id << "\n";
  if (args.Has("--no-wait")) return 0;

  const hbrb::TrainingJob final_status = client.WatchJob(
      job_id, [](const hbrb::TrainingJob& s) { ProgressBar("train", s.progress, s.stage); });
  EndProgress();
  PrintJob(final_status);
  if (final_status.state != hbrb::JobState::kSucceeded) return 1;
  SaveDownload(client, job_id, args.Get("--out", "vocabulary.hbrb"));
  if (args.Has("--activate")) {
    const auto info = client.ActivateVocabulary(job_id);
    std::cout << "now serving " << Hex(info.checksum) << "\n";
  }
  return 0;
}

// The loop detector's options from the command line: the library's defaults
// where a flag is absent.
hbrb::LoopDetectorOptions LoopOptionsFromFlags(const Arguments& args) {
  hbrb::LoopDetectorOptions options;
  options.recent_exclusion = static_cast<std::size_t>(
      args.Number("--exclude", static_cast<long>(options.recent_exclusion)));
  options.max_results = static_cast<std::size_t>(
      args.Number("--max-results", static_cast<long>(options.max_results)));
  options.min_normalized_score = args.Real("--alpha", options.min_normalized_score);
  options.temporal_consistency =
      static_cast<int>(args.Number("--consistency", options.temporal_consistency));
  options.geometry.min_inliers = static_cast<std::size_t>(
      args.Number("--min-inliers", static_cast<long>(options.geometry.min_inliers)));
  if (args.Has("--no-geometry")) options.verify_geometry = false;
  return options;
}

int RunLoops(Client& client, const Arguments& args) {
  const std::string folder = args.Get("--images", "");
  if (folder.empty()) throw UsageError("usage: hbrb_client loops --images DIR [options]");
  const hbrb::LoopDetectorOptions options = LoopOptionsFromFlags(args);
  const int max_features = static_cast<int>(args.Number("--max-features", 1000));
  const std::vector<std::string> paths = hbrb::ListImages({folder});
  const std::string db = args.Get("--database", "loops-" + std::to_string(::getpid()));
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
  try {
    for (std::size_t i = 0; i < paths.size(); ++i) {
      hbrb::Frame frame = hbrb::client::ImageFrame(paths[i], max_features);
      frame.timestamp = static_cast<double>(i);
      const hbrb::LoopResult result = client.DetectLoop(db, frame, /*add=*/true, options);
      image_of_entry[result.query_id] = name_of(paths[i]);
      ++statuses[result.status];
      if (!result.detected()) continue;
      const auto matched = image_of_entry.find(result.match);
      const std::string match_name = matched != image_of_entry.end()
                                         ? matched->second
                                         : "entry " + std::to_string(result.match);
      char text[160];
      std::snprintf(text, sizeof(text), "  score %.4f  normalised %.3f  inliers %zu/%zu",
                    result.score, result.normalized_score, result.inliers, result.matches);
      std::cout << name_of(paths[i]) << " -> " << match_name << text << "\n";
    }
  } catch (...) {
    if (created && !args.Has("--keep")) client.DropDatabase(db);
    throw;
  }
  std::cout << statuses[hbrb::LoopStatus::kLoop] << " loops in " << paths.size() << " frames:";
  for (hbrb::LoopStatus status :
       {hbrb::LoopStatus::kLoop, hbrb::LoopStatus::kTooEarly, hbrb::LoopStatus::kNoCandidate,
        hbrb::LoopStatus::kNotConsistent, hbrb::LoopStatus::kFailedGeometry}) {
    std::cout << " " << hbrb::LoopStatusName(status) << " " << statuses[status];
  }
  std::cout << "\n";
  if (created && !args.Has("--keep")) {
    client.DropDatabase(db);
  } else {
    std::cerr << "kept database " << db << "\n";
  }
  return 0;
}

int Dispatch(Client& client, const std::string& command, const Arguments& args) {
  if (command == "info") return RunInfo(client);
  if (command == "health") {
    const bool healthy = client.Healthy();
    std::cout << (healthy ? "SERVING" : "NOT_SERVING") << "\n";
    return healthy ? 0 : 1;
  }
  if (command == "transform") return RunTransform(client, args);
  if (command == "score") return RunScore(client, args);
  if (command == "db") return RunDb(client, args);
  if (command == "train") return RunTrain(client, args);
  if (command == "loops") return RunLoops(client, args);
  if (command == "jobs") {
    for (const auto& job : client.ListJobs()) PrintJob(job);
    return 0;
  }
  if (command == "job" || command == "cancel" || command == "activate") {
    Need(args, 1, "hbrb_client job|cancel|activate JOB");
    const std::string& id = args.positional[0];
    if (command == "job") PrintJob(client.GetJob(id));
    if (command == "cancel") PrintJob(client.CancelJob(id));
    if (command == "activate") {
      std::cout << "now serving " << Hex(client.ActivateVocabulary(id).checksum) << "\n";
    }
    return 0;
  }
  if (command == "download") {
    if (!args.Has("--out")) throw UsageError("usage: hbrb_client download [--job JOB] --out FILE");
    SaveDownload(client, args.Get("--job", ""), args.Get("--out", ""));
    return 0;
  }
  throw UsageError("unknown command '" + command + "'");
}

}  // namespace

int main(int argc, char** argv) {
  const std::vector<std::string> all(argv + 1, argv + argc);
  ClientOptions options;
  if (const char* token = std::getenv("HBRB_TOKEN")) options.token = token;
  try {
    std::size_t i = 0;
    for (; i < all.size() && all[i].rfind("--", 0) == 0; ++i) {
      const std::string& flag = all[i];
      if (flag == "--help" || flag == "-h") {
        std::cout << kUsage;
        return 0;
      }
      if (flag == "--tls") {
        options.tls = true;
        continue;
      }
      if (i + 1 >= all.size()) throw UsageError(flag + " needs a value");
      const std::string& value = all[++i];
      if (flag == "--server")
        options.server = value;
      else if (flag == "--token")
        options.token = value;
      else if (flag == "--tls-ca")
        options.tls = true, options.tls_ca = value;
      else if (flag == "--tls-cert")
        options.tls = true, options.tls_cert = value;
      else if (flag == "--tls-key")
        options.tls = true, options.tls_key = value;
      else if (flag == "--tls-server-name")
        options.tls_server_name = value;
      else if (flag == "--deadline-ms") {
        Arguments deadline;
        deadline.flags.emplace(flag, value);
        options.deadline = std::chrono::milliseconds(deadline.Number(flag, 30000));
      } else {
        throw UsageError("unknown option " + flag);
      }
    }
    if (i >= all.size()) throw UsageError("no command given");
    const std::string command = all[i];
    const Arguments args = Parse(all, i + 1);
    Client client(options);
    return Dispatch(client, command, args);
  } catch (const UsageError& e) {
    std::cerr << "hbrb_client: " << e.what() << "\nRun 'hbrb_client --help' for usage.\n";
    return 2;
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
  } catch (const hbrb::Error& e) {
    std::cerr << "hbrb_client: " << e.what() << "\n";
    return 5;
  }
}
