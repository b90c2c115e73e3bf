// The service over loopback: an in-process hbrb_server on 127.0.0.1 and the
// C++ client. Transform of 1000 descriptors on a full k=10, L=6 tree (latency
// percentiles at low load, throughput with concurrent clients), Query on a
// 10,000-entry place database, Score of two vectors.
//
// On real data (ORB on the shared training photographs, a k=10, L=6 vocabulary
// trained on nine tenths of them in the setup): Query of held-out images on place
// databases of 10,000 and 100,000 entries made from the real vectors, and
// AddEntry to durable databases under a fresh data directory, per sync policy
// and number of concurrent clients, against the in-memory PlaceStore::Add alone.
// The real data takes ~10-30 s to set up (plus ~40 s to fill the 100,000-entry
// database); run the durable adds in a process of their own, as the filled
// database slows the allocator down.
//
// Run: service_bench --benchmark_repetitions=3 --benchmark_report_aggregates_only=true
//      service_bench --benchmark_filter='Durable|InProcess' --benchmark_repetitions=3 ...
// Counters p50_us / p99_us are the per-call latency percentiles of a run.
#include <arpa/inet.h>
#include <benchmark/benchmark.h>
#include <netinet/in.h>
#include <netinet/tcp.h>
#include <sys/socket.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cerrno>
#include <chrono>
#include <cstring>
#include <filesystem>
#include <map>
#include <mutex>
#include <random>
#include <stdexcept>
#include <thread>

#include "hbrb/client/client.h"
#include "hbrb/core/scoring.h"
#include "hbrb/features/features.h"
#include "hbrb/io/io.h"
#include "hbrb/rpc/convert.h"
#include "hbrb/server/server.h"
#include "hbrb/train/descriptor_file.h"
#include "hbrb/train/train.h"
#include "hbrb/v1/hbrb.grpc.pb.h"
#include "test_support.h"

namespace hbrb {
namespace {

using Clock = std::chrono::steady_clock;

struct Fixture {
  VocabularyPtr vocabulary;
  std::unique_ptr<server::Server> server;
  std::string address;
  std::vector<std::vector<std::uint8_t>> inputs;  // 1000 descriptors each.
  std::vector<BowVector> vectors;

  Fixture() {
    vocabulary = Vocabulary::FromSpec(testing::FullTreeSpec(10, 6, 2024), "full k10 L6");
    server::ServerOptions options;
    options.listen = "127.0.0.1:0";
    options.access_log = false;  // Timed calls, not their log lines.
    server = std::make_unique<server::Server>(
        server::MakeServedVocabulary(vocabulary, VocabularyFormat::kNative, "bench"), options,
        server::TrainerFunction{});
    server->Start();
    address = "127.0.0.1:" + std::to_string(server->port());
    for (std::uint32_t i = 0; i < 64; ++i) {
      inputs.push_back(testing::RandomDescriptors(1000, 500 + i));
      BowVector bow;
      vocabulary->Transform(inputs.back().data(), 1000, &bow);
      vectors.push_back(std::move(bow));
    }
  }

  client::ClientOptions Options() const {
    client::ClientOptions options;
    options.server = address;
    return options;
  }
};

Fixture& Shared() {
  static Fixture* fixture = new Fixture();
  return *fixture;
}

// Per-call latencies of all threads of one benchmark run.
class Latencies {
 public:
  void Add(const std::vector<double>& micros) {
    std::lock_guard lock(mutex_);
    all_.insert(all_.end(), micros.begin(), micros.end());
  }
  void Report(benchmark::State& state) {
    std::lock_guard lock(mutex_);
    if (all_.empty()) return;
    std::sort(all_.begin(), all_.end());
    auto at = [&](double q) { return all_[static_cast<std::size_t>(q * (all_.size() - 1))]; };
    state.counters["p50_us"] = at(0.50);
    state.counters["p99_us"] = at(0.99);
    all_.clear();
  }

 private:
  std::mutex mutex_;
  std::vector<double> all_;
};

Latencies& TransformLatencies() {
  static Latencies latencies;
  return latencies;
}

void BM_Transform1000(benchmark::State& state) {
  Fixture& fixture = Shared();
  client::Client client(fixture.Options());
  client.Transform(fixture.inputs[0]);  // Connect outside the timing.
  std::vector<double> micros;
  std::size_t next = static_cast<std::size_t>(state.thread_index()) * 7;
  for (auto _ : state) {
    const auto start = Clock::now();
    auto result = client.Transform(fixture.inputs[next++ % fixture.inputs.size()]);
    micros.push_back(std::chrono::duration<double, std::micro>(Clock::now() - start).count());
    benchmark::DoNotOptimize(result);
  }
  state.SetItemsProcessed(static_cast<std::int64_t>(state.iterations()));
  TransformLatencies().Add(micros);
  if (state.thread_index() == 0) TransformLatencies().Report(state);
}
// One client: low load. Several clients at once: saturation (req/s =
// items_per_second summed over threads).
BENCHMARK(BM_Transform1000)->UseRealTime()->Threads(1);
BENCHMARK(BM_Transform1000)->UseRealTime()->Threads(4);
BENCHMARK(BM_Transform1000)->UseRealTime()->Threads(8);

// One client sending its transforms as messages of one TransformStream
// (client::TransformSession): the latency of a 1000-descriptor transform
// without a call's own setup (headers, stream creation, deadline), against
// BM_Transform1000's unary calls.
void BM_Transform1000Stream(benchmark::State& state) {
  Fixture& fixture = Shared();
  client::Client client(fixture.Options());
  client::TransformSession session(client);
  session.Transform(fixture.inputs[0]);  // Open the stream outside the timing.
  std::vector<double> micros;
  std::size_t next = 0;
  for (auto _ : state) {
    const std::vector<std::uint8_t>& input = fixture.inputs[next++ % fixture.inputs.size()];
    const auto start = Clock::now();
    TransformResult result = session.Transform(input);
    micros.push_back(std::chrono::duration<double, std::micro>(Clock::now() - start).count());
    benchmark::DoNotOptimize(result);
  }
  session.Close();
  Latencies latencies;
  latencies.Add(micros);
  latencies.Report(state);
  state.SetItemsProcessed(static_cast<std::int64_t>(state.iterations()));
}
BENCHMARK(BM_Transform1000Stream)->UseRealTime();

// The same transforms in process, no RPC: the baseline of BM_Transform1000's
// one-client latency (ratios p50 / p50, p99 / p99 of one run).
void BM_Transform1000InProcess(benchmark::State& state) {
  Fixture& fixture = Shared();
  std::vector<double> micros;
  std::size_t next = 0;
  BowVector bow;
  for (auto _ : state) {
    const auto start = Clock::now();
    fixture.vocabulary->Transform(fixture.inputs[next++ % fixture.inputs.size()].data(), 1000,
                                  &bow);
    micros.push_back(std::chrono::duration<double, std::micro>(Clock::now() - start).count());
    benchmark::DoNotOptimize(bow.data());
  }
  Latencies latencies;
  latencies.Add(micros);
  latencies.Report(state);
  state.SetItemsProcessed(static_cast<std::int64_t>(state.iterations()));
}
BENCHMARK(BM_Transform1000InProcess)->UseRealTime();

// Where a one-client Transform's time goes: every step of the call that runs
// in this process, timed on its own (medians, microseconds), in the order of
// a call: the client builds and serialises the request, the server parses
// it, transforms straight from the request's bytes, fills and serialises the
// response, the client parses and converts it. rpc_p50_us is the whole call
// over loopback in the same run; transport_and_handoffs_us is what the steps
// leave of it (gRPC's framing, the loopback socket, thread hand-offs and
// queueing). rpc_one_descriptor_us, a Transform of one descriptor, is the
// part of a call that does not grow with the payload.
void BM_Transform1000Breakdown(benchmark::State& state) {
  Fixture& fixture = Shared();
  client::Client client(fixture.Options());
  client.Transform(fixture.inputs[0]);
  constexpr int kSteps = 10;
  const char* names[kSteps] = {
      "build_request_us", "serialize_request_us",  "parse_request_us",  "transform_us",
      "fill_response_us", "serialize_response_us", "parse_response_us", "convert_response_us",
      "rpc_us",           "rpc_one_descriptor_us"};
  std::vector<std::vector<double>> micros(kSteps);
  std::size_t next = 0;
  for (auto _ : state) {
    const std::vector<std::uint8_t>& input = fixture.inputs[next++ % fixture.inputs.size()];
    double step_us[kSteps];
    auto t = Clock::now();
    auto lap = [&](int step) {
      const auto now = Clock::now();
      step_us[step] = std::chrono::duration<double, std::micro>(now - t).count();
      t = now;
    };
    v1::TransformRequest request;
    request.set_descriptors(input.data(), input.size());
    request.set_levelsup(0);
    lap(0);
    std::string request_bytes = request.SerializeAsString();
    lap(1);
    v1::TransformRequest received;
    received.ParseFromString(request_bytes);
    lap(2);
    BowVector bow;
    fixture.vocabulary->Transform(proto::DescriptorData(received.descriptors()),
                                  proto::DescriptorCount(received.descriptors(), "descriptors"),
                                  &bow);
    lap(3);
    v1::TransformResponse response;
    proto::ToProto(bow, response.mutable_bow());
    response.set_vocabulary_checksum(fixture.vocabulary->checksum());
    response.set_num_descriptors(1000);
    lap(4);
    std::string response_bytes = response.SerializeAsString();
    lap(5);
    v1::TransformResponse answer;
    answer.ParseFromString(response_bytes);
    lap(6);
    TransformResult result = proto::FromProto(answer);
    lap(7);
    benchmark::DoNotOptimize(result);
    auto remote = client.Transform(input);
    lap(8);
    benchmark::DoNotOptimize(remote);
    auto one = client.Transform(input.data(), 1);
    lap(9);
    benchmark::DoNotOptimize(one);
    for (int step = 0; step < kSteps; ++step) micros[step].push_back(step_us[step]);
  }
  double in_process = 0;
  for (int step = 0; step < kSteps; ++step) {
    std::sort(micros[step].begin(), micros[step].end());
    const double median = micros[step][micros[step].size() / 2];
    state.counters[names[step]] = median;
    if (step < 8) in_process += median;
  }
  state.counters["steps_sum_us"] = in_process;
  state.counters["transport_and_handoffs_us"] = state.counters["rpc_us"] - in_process;
}
BENCHMARK(BM_Transform1000Breakdown)->UseRealTime();

// The floor of any transport on this machine: the same transforms through a
// plain loopback TCP socket (TCP_NODELAY, blocking reads, one thread on each
// side), with no framing beyond a count and no serialisation beyond copying
// words and values; the request and the answer are about the sizes of
// BM_Transform1000's. descriptors is the number per call (1: the round trip
// alone); spin:1 makes both sides poll their socket without sleeping, so that
// no thread is woken: what spin:0 takes above spin:1 is the wake-ups.
// server_transform_us is the median transform on the serving thread. What
// BM_Transform1000 takes above this is gRPC's; what this takes above
// BM_Transform1000InProcess is the loopback's and the two wake-ups of a round
// trip.
class RawSocketTransformServer {
 public:
  RawSocketTransformServer(const Vocabulary& vocabulary, bool spin)
      : vocabulary_(vocabulary), spin_(spin) {
    listener_ = socket(AF_INET, SOCK_STREAM, 0);
    sockaddr_in address{};
    address.sin_family = AF_INET;
    address.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    socklen_t length = sizeof(address);
    if (listener_ < 0 || bind(listener_, reinterpret_cast<sockaddr*>(&address), length) != 0 ||
        listen(listener_, 1) != 0 ||
        getsockname(listener_, reinterpret_cast<sockaddr*>(&address), &length) != 0) {
      if (listener_ >= 0) close(listener_);
      throw std::runtime_error("raw socket server: cannot listen on 127.0.0.1");
    }
    port_ = ntohs(address.sin_port);
    thread_ = std::thread([this] { Serve(); });
  }
  ~RawSocketTransformServer() {
    shutdown(listener_, SHUT_RDWR);  // Ends an accept that no client answered.
    if (thread_.joinable()) thread_.join();
    close(listener_);
  }
  int port() const { return port_; }
  // The median time of the transforms themselves on the serving thread; call
  // after the client has closed its socket.
  double MedianTransformMicros() {
    thread_.join();
    if (transform_micros_.empty()) return 0;
    std::sort(transform_micros_.begin(), transform_micros_.end());
    return transform_micros_[transform_micros_.size() / 2];
  }

  // Reads or writes exactly `bytes`; false once the peer has gone. A spinning
  // read polls the socket until the bytes are there instead of sleeping.
  static bool ReadAll(int fd, void* data, std::size_t bytes, bool spin = false) {
    auto* at = static_cast<std::uint8_t*>(data);
    while (bytes > 0) {
      const ssize_t got = recv(fd, at, bytes, spin ? MSG_DONTWAIT : 0);
      if (got < 0 && spin && (errno == EAGAIN || errno == EWOULDBLOCK)) continue;
      if (got <= 0) return false;
      at += got;
      bytes -= static_cast<std::size_t>(got);
    }
    return true;
  }
  static bool WriteAll(int fd, const void* data, std::size_t bytes) {
    const auto* at = static_cast<const std::uint8_t*>(data);
    while (bytes > 0) {
      const ssize_t put = write(fd, at, bytes);
      if (put <= 0) return false;
      at += put;
      bytes -= static_cast<std::size_t>(put);
    }
    return true;
  }
  static void NoDelay(int fd) {
    const int one = 1;
    setsockopt(fd, IPPROTO_TCP, TCP_NODELAY, &one, sizeof(one));
  }

 private:
  void Serve() {
    const int fd = accept(listener_, nullptr, nullptr);
    if (fd < 0) return;
    NoDelay(fd);
    std::vector<std::uint8_t> descriptors;
    std::vector<std::uint8_t> answer;
    BowVector bow;
    std::uint32_t n = 0;
    while (ReadAll(fd, &n, sizeof(n), spin_) && n <= 100000) {
      descriptors.resize(std::size_t{n} * kDescriptorBytes);
      if (!ReadAll(fd, descriptors.data(), descriptors.size(), spin_)) break;
      const auto start = Clock::now();
      vocabulary_.Transform(descriptors.data(), n, &bow);
      transform_micros_.push_back(
          std::chrono::duration<double, std::micro>(Clock::now() - start).count());
      const auto m = static_cast<std::uint32_t>(bow.size());
      answer.resize(sizeof(m) + bow.size() * 12);
      std::memcpy(answer.data(), &m, sizeof(m));
      for (std::size_t i = 0; i < bow.size(); ++i) {
        std::memcpy(answer.data() + 4 + i * 12, &bow[i].word, 4);
        std::memcpy(answer.data() + 8 + i * 12, &bow[i].value, 8);
      }
      if (!WriteAll(fd, answer.data(), answer.size())) break;
    }
    close(fd);
  }

  const Vocabulary& vocabulary_;
  const bool spin_;
  std::vector<double> transform_micros_;  // Of the serving thread.
  int listener_ = -1;
  int port_ = 0;
  std::thread thread_;
};

void BM_TransformRawSocket(benchmark::State& state) {
  Fixture& fixture = Shared();
  const bool spin = state.range(1) != 0;
  RawSocketTransformServer server(*fixture.vocabulary, spin);
  const int fd = socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in address{};
  address.sin_family = AF_INET;
  address.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  address.sin_port = htons(static_cast<std::uint16_t>(server.port()));
  if (fd < 0 || connect(fd, reinterpret_cast<sockaddr*>(&address), sizeof(address)) != 0) {
    state.SkipWithError("cannot connect to the raw socket server");
    if (fd >= 0) close(fd);
    return;
  }
  RawSocketTransformServer::NoDelay(fd);
  const auto n = static_cast<std::uint32_t>(state.range(0));
  std::vector<std::uint8_t> request;
  std::vector<std::uint8_t> answer;
  BowVector bow;
  std::vector<double> micros;
  std::size_t next = 0;
  for (auto _ : state) {
    const std::vector<std::uint8_t>& input = fixture.inputs[next++ % fixture.inputs.size()];
    const auto start = Clock::now();
    request.resize(sizeof(n) + n * kDescriptorBytes);
    std::memcpy(request.data(), &n, sizeof(n));
    std::memcpy(request.data() + sizeof(n), input.data(), n * kDescriptorBytes);
    std::uint32_t m = 0;
    if (!RawSocketTransformServer::WriteAll(fd, request.data(), request.size()) ||
        !RawSocketTransformServer::ReadAll(fd, &m, sizeof(m), spin)) {
      state.SkipWithError("the raw socket server went away");
      break;
    }
    answer.resize(std::size_t{m} * 12);
    if (!RawSocketTransformServer::ReadAll(fd, answer.data(), answer.size(), spin)) {
      state.SkipWithError("the raw socket server went away");
      break;
    }
    bow.resize(m);
    for (std::size_t i = 0; i < m; ++i) {
      std::memcpy(&bow[i].word, answer.data() + i * 12, 4);
      std::memcpy(&bow[i].value, answer.data() + 4 + i * 12, 8);
    }
    micros.push_back(std::chrono::duration<double, std::micro>(Clock::now() - start).count());
    benchmark::DoNotOptimize(bow.data());
  }
  close(fd);  // The server thread sees the end and returns.
  state.counters["server_transform_us"] = server.MedianTransformMicros();
  Latencies latencies;
  latencies.Add(micros);
  latencies.Report(state);
  state.SetItemsProcessed(static_cast<std::int64_t>(state.iterations()));
}
BENCHMARK(BM_TransformRawSocket)
    ->UseRealTime()
    ->ArgNames({"descriptors", "spin"})
    ->ArgsProduct({{1000, 1}, {0, 1}});

// Times one Query RPC per iteration, cycling through `queries`, and reports
// the latency percentiles.
void TimeQueries(benchmark::State& state, client::Client& client, const std::string& database,
                 const std::vector<BowVector>& queries) {
  std::vector<double> micros;
  std::size_t next = 0;
  for (auto _ : state) {
    const BowVector& query = queries[next++ % queries.size()];
    const auto start = Clock::now();
    auto hits = client.Query(database, query);
    micros.push_back(std::chrono::duration<double, std::micro>(Clock::now() - start).count());
    benchmark::DoNotOptimize(hits);
  }
  Latencies latencies;
  latencies.Add(micros);
  latencies.Report(state);
  state.SetItemsProcessed(static_cast<std::int64_t>(state.iterations()));
}

void BM_Query10k(benchmark::State& state) {
  Fixture& fixture = Shared();
  client::Client client(fixture.Options());
  static std::once_flag filled;
  std::call_once(filled, [&] {
    client.CreateDatabase("bench");
    for (std::uint32_t i = 0; i < 10000; ++i) {
      client.AddEntry("bench", fixture.vectors[i % fixture.vectors.size()]);
    }
  });
  TimeQueries(state, client, "bench", fixture.vectors);
}
BENCHMARK(BM_Query10k)->UseRealTime()->Unit(benchmark::kMillisecond);

void BM_ScoreVectors(benchmark::State& state) {
  Fixture& fixture = Shared();
  client::Client client(fixture.Options());
  std::size_t next = 0;
  for (auto _ : state) {
    const double score = client.Score(fixture.vectors[next % 64], fixture.vectors[(next + 1) % 64]);
    ++next;
    benchmark::DoNotOptimize(score);
  }
  state.SetItemsProcessed(static_cast<std::int64_t>(state.iterations()));
}
BENCHMARK(BM_ScoreVectors)->UseRealTime();

namespace fs = std::filesystem;

double SecondsSince(Clock::time_point start) {
  return std::chrono::duration<double>(Clock::now() - start).count();
}

// Real bag-of-words statistics. Of the shared training photographs every tenth
// is held out as a query; the others train the vocabulary and are the sources
// of database entries.
struct RealWords {
  std::string missing;                            // Why there is no data; empty when there is.
  VocabularyPtr vocabulary;                       // Trained on the training images.
  std::vector<std::vector<WordId>> source_words;  // Per source image: the word of each feature.
  std::vector<BowVector> source_vectors;          // Per source image: its vector.
  std::vector<WordId> pooled_words;      // Words of all source features: the empirical frequency.
  std::vector<BowVector> query_vectors;  // Per held-out image: its vector.
  double extraction_seconds = 0;         // ORB (0 when the descriptor cache was read).
  double training_seconds = 0;           // TrainVocabulary.
  std::size_t training_descriptors = 0;  // Descriptors the vocabulary was trained on.
};

constexpr int kRealLevels = 6;

// ORB descriptors (1000 features, the default OrbOptions) of every image of
// train/, cached under the temp folder in the file train_bench uses.
TrainingSet TrainingPhotographs(const fs::path& folder, double* extraction_seconds) {
  const fs::path cache = fs::temp_directory_path() / "hbrb-bench-train-train-0.desc";
  try {
    return ReadDescriptorFile(cache.string());
  } catch (const Error&) {
    const auto start = Clock::now();
    TrainingSet set = ExtractTrainingSet(ListImages({folder.string()}), OrbOptions(), 2, nullptr);
    *extraction_seconds = SecondsSince(start);
    WriteDescriptorFile(cache.string(), set);
    return set;
  }
}

const RealWords& Real() {
  static const RealWords* real = [] {
    auto* r = new RealWords();
    const fs::path folder = testing::DataPath("train");
    if (folder.empty()) {
      r->missing = "shared data missing: " + (testing::DataDir() / "train").string() +
                   " (real ORB vectors; set HBRB_DATA_DIR)";
      return r;
    }
    const TrainingSet photographs = TrainingPhotographs(folder, &r->extraction_seconds);
    TrainingSet training;
    std::vector<std::size_t> sources, queries;
    for (std::size_t i = 0; i < photographs.num_images(); ++i) {
      const std::size_t begin = photographs.image_offsets[i];
      const std::size_t count = photographs.image_offsets[i + 1] - begin;
      if (count == 0) continue;
      if (i % 10 == 9) {
        queries.push_back(i);
      } else {
        training.AddImage(photographs.descriptors.data() + begin * kDescriptorBytes, count);
        sources.push_back(i);
      }
    }
    if (training.size() == 0 || queries.empty() || sources.empty()) {
      r->missing = "no ORB features in " + folder.string();
      return r;
    }
    r->training_descriptors = training.size();
    TrainOptions options;
    options.k = 10;
    options.L = kRealLevels;
    options.clusterer = Clusterer::kConsistent;
    options.threads = 2;
    options.seed = 2024;
    options.record_training_words = false;
    const auto start = Clock::now();
    r->vocabulary = TrainVocabulary(std::move(training), options).vocabulary;
    r->training_seconds = SecondsSince(start);
    for (std::size_t i : sources) {
      const std::size_t begin = photographs.image_offsets[i];
      const std::size_t count = photographs.image_offsets[i + 1] - begin;
      std::vector<WordId> words(count);
      r->vocabulary->Quantize(photographs.descriptors.data() + begin * kDescriptorBytes, count,
                              words.data());
      BowVector bow;
      BuildBowVector(*r->vocabulary, words.data(), words.size(), &bow);
      r->pooled_words.insert(r->pooled_words.end(), words.begin(), words.end());
      r->source_words.push_back(std::move(words));
      r->source_vectors.push_back(std::move(bow));
    }
    for (std::size_t i : queries) {
      const std::size_t begin = photographs.image_offsets[i];
      BowVector bow;
      r->vocabulary->Transform(photographs.descriptors.data() + begin * kDescriptorBytes,
                               photographs.image_offsets[i + 1] - begin, &bow);
      r->query_vectors.push_back(std::move(bow));
    }
    return r;
  }();
  return *real;
}

// A memory-only server of the real vocabulary.
struct RealServer {
  std::unique_ptr<server::Server> server;
  std::string address;
};

RealServer& RealQueryServer() {
  static RealServer* served = [] {
    auto* s = new RealServer();
    server::ServerOptions options;
    options.listen = "127.0.0.1:0";
    options.access_log = false;  // Timed calls, not their log lines.
    s->server = std::make_unique<server::Server>(
        server::MakeServedVocabulary(Real().vocabulary, VocabularyFormat::kNative, "trained"),
        options, server::TrainerFunction{});
    s->server->Start();
    s->address = "127.0.0.1:" + std::to_string(s->server->port());
    return s;
  }();
  return *served;
}

// A database of the real query server filled with `entries` entries, and the
// statistics of its inverted index.
struct FilledDatabase {
  std::string name;
  double mean_posting_length = 0;  // Postings per word that has any.
  double postings_per_query = 0;   // Postings a held-out query walks, on average.
  double words_per_entry = 0;      // Mean entry vector size.
  double fill_seconds = 0;         // Making and adding the entries.
  double in_process_p50_us = 0;    // Median PlaceStore::Query of the held-out vectors, no RPC.
};

// Each entry is a random source image whose features keep their word with
// probability 3/4 and otherwise take a word drawn from the pooled words of all
// source features; BuildBowVector then weights and normalises it exactly as
// Transform does. Posting lists so follow the real word frequencies, while no
// two entries are the same.
const FilledDatabase& FilledRealDatabase(std::size_t entries) {
  static std::map<std::size_t, FilledDatabase> filled;
  auto it = filled.find(entries);
  if (it != filled.end()) return it->second;
  const RealWords& real = Real();
  RealServer& served = RealQueryServer();
  FilledDatabase result;
  result.name = "real" + std::to_string(entries);
  const auto start = Clock::now();
  const std::uint32_t checksum = real.vocabulary->checksum();
  served.server->databases().Create(result.name, checksum, real.vocabulary->scoring());
  std::shared_ptr<PlaceStore> database = served.server->databases().Get(result.name);
  std::mt19937_64 random(entries);
  std::uniform_int_distribution<std::size_t> pick_source(0, real.source_words.size() - 1);
  std::uniform_int_distribution<std::size_t> pick_pooled(0, real.pooled_words.size() - 1);
  std::bernoulli_distribution replace(0.25);
  std::vector<std::uint32_t> document_frequency(real.vocabulary->num_words(), 0);
  std::size_t postings = 0;
  std::vector<WordId> words;
  for (std::size_t e = 0; e < entries; ++e) {
    words = real.source_words[pick_source(random)];
    for (WordId& word : words) {
      if (replace(random)) word = real.pooled_words[pick_pooled(random)];
    }
    BowVector bow;
    BuildBowVector(*real.vocabulary, words.data(), words.size(), &bow);
    for (const BowEntry& entry : bow) ++document_frequency[entry.word];
    postings += bow.size();
    database->Add(std::move(bow));
  }
  result.fill_seconds = SecondsSince(start);
  const auto used_words = static_cast<std::size_t>(std::count_if(
      document_frequency.begin(), document_frequency.end(), [](std::uint32_t n) { return n > 0; }));
  result.mean_posting_length = static_cast<double>(postings) / static_cast<double>(used_words);
  result.words_per_entry = static_cast<double>(postings) / static_cast<double>(entries);
  double walked = 0;
  for (const BowVector& query : real.query_vectors) {
    for (const BowEntry& entry : query) walked += document_frequency[entry.word];
  }
  result.postings_per_query = walked / static_cast<double>(real.query_vectors.size());
  std::vector<double> micros;
  for (const BowVector& query : real.query_vectors) {
    const auto query_start = Clock::now();
    benchmark::DoNotOptimize(database->Query(query));
    micros.push_back(std::chrono::duration<double, std::micro>(Clock::now() - query_start).count());
  }
  std::nth_element(micros.begin(), micros.begin() + micros.size() / 2, micros.end());
  result.in_process_p50_us = micros[micros.size() / 2];
  return filled.emplace(entries, std::move(result)).first->second;
}

// Query RPCs with the vectors of held-out images (max 10 results, as the
// client's default) on a database of range(0) entries built from real ones.
void BM_QueryLargeDatabase(benchmark::State& state) {
  const RealWords& real = Real();
  if (!real.missing.empty()) {
    state.SkipWithError(real.missing.c_str());
    return;
  }
  const FilledDatabase& database = FilledRealDatabase(static_cast<std::size_t>(state.range(0)));
  client::ClientOptions options;
  options.server = RealQueryServer().address;
  client::Client client(options);
  client.Query(database.name, real.query_vectors[0]);  // Connect outside the timing.
  TimeQueries(state, client, database.name, real.query_vectors);
  double query_words = 0;
  for (const BowVector& query : real.query_vectors) query_words += query.size();
  state.counters["entries"] = static_cast<double>(state.range(0));
  state.counters["mean_posting_len"] = database.mean_posting_length;
  state.counters["postings_per_query"] = database.postings_per_query;
  state.counters["words_per_entry"] = database.words_per_entry;
  state.counters["words_per_query"] = query_words / static_cast<double>(real.query_vectors.size());
  state.counters["vocabulary_words"] = static_cast<double>(real.vocabulary->num_words());
  state.counters["training_s"] = real.training_seconds;
  state.counters["fill_s"] = database.fill_seconds;
  state.counters["in_process_p50_us"] = database.in_process_p50_us;
}
BENCHMARK(BM_QueryLargeDatabase)
    ->ArgName("entries")
    ->Arg(10000)
    ->Arg(100000)
    ->UseRealTime()
    ->Unit(benchmark::kMillisecond);

// A server with a data directory of its own, one durable database and its
// clients, made afresh for every run of BM_AddDurable.
struct DurableRun {
  fs::path data_dir;
  std::unique_ptr<server::Server> server;
  std::vector<std::unique_ptr<client::Client>> clients;  // One, or one per client thread.
};
DurableRun* durable_run = nullptr;

constexpr std::size_t kAddsPerIteration = 1024;
constexpr char kDurableDatabase[] = "places";

// range(0): SyncPolicy, range(1): concurrent clients, range(2): 1 when they
// share one Client (one channel), 0 when each has its own.
void StartDurableServer(const benchmark::State& state) {
  const RealWords& real = Real();
  if (!real.missing.empty()) return;
  static std::atomic<int> runs{0};
  durable_run = new DurableRun();
  durable_run->data_dir =
      fs::temp_directory_path() / ("hbrb-bench-durable-" + std::to_string(::getpid()) + "-" +
                                   std::to_string(runs.fetch_add(1)));
  fs::remove_all(durable_run->data_dir);
  fs::create_directories(durable_run->data_dir);
  server::ServerOptions options;
  options.listen = "127.0.0.1:0";
  options.access_log = false;  // Timed calls, not their log lines.
  options.data_dir = durable_run->data_dir.string();
  options.store.sync = static_cast<SyncPolicy>(state.range(0));
  durable_run->server = std::make_unique<server::Server>(
      server::MakeServedVocabulary(real.vocabulary, VocabularyFormat::kNative, "trained"), options,
      server::TrainerFunction{});
  durable_run->server->Start();
  client::ClientOptions client_options;
  client_options.server = "127.0.0.1:" + std::to_string(durable_run->server->port());
  const auto clients = state.range(2) == 1 ? 1 : state.range(1);
  for (std::int64_t c = 0; c < clients; ++c) {
    durable_run->clients.push_back(std::make_unique<client::Client>(client_options));
    durable_run->clients.back()->Healthy();  // Connect outside the timing.
  }
  durable_run->clients.front()->CreateDatabase(kDurableDatabase);
}

void StopDurableServer(const benchmark::State&) {
  if (durable_run == nullptr) return;
  durable_run->clients.clear();
  durable_run->server->Shutdown();
  durable_run->server.reset();
  std::error_code ignored;
  fs::remove_all(durable_run->data_dir, ignored);
  delete durable_run;
  durable_run = nullptr;
}

const char* SyncPolicyLabel(SyncPolicy policy) {
  switch (policy) {
    case SyncPolicy::kEveryWrite:
      return "every-write";
    case SyncPolicy::kGroupCommit:
      return "group-commit";
    case SyncPolicy::kNone:
      return "none (not durable)";
  }
  return "";
}

// kAddsPerIteration AddEntry RPCs of real image vectors per iteration, split
// evenly over range(1) client threads; items_per_second is acknowledged adds
// per second.
void BM_AddDurable(benchmark::State& state) {
  const RealWords& real = Real();
  if (!real.missing.empty()) {
    state.SkipWithError(real.missing.c_str());
    return;
  }
  const auto threads = static_cast<std::size_t>(state.range(1));
  const std::size_t per_thread = kAddsPerIteration / threads;
  Latencies latencies;
  std::atomic<std::size_t> failures{0};
  std::string failure;
  std::mutex failure_mutex;
  std::size_t round = 0;
  for (auto _ : state) {
    std::vector<std::thread> workers;
    for (std::size_t t = 0; t < threads; ++t) {
      workers.emplace_back([&, t] {
        client::Client& client = *durable_run->clients[t % durable_run->clients.size()];
        std::vector<double> micros;
        micros.reserve(per_thread);
        for (std::size_t i = 0; i < per_thread; ++i) {
          const std::size_t add = (round * threads + t) * per_thread + i;
          const BowVector& bow = real.source_vectors[add % real.source_vectors.size()];
          const auto start = Clock::now();
          try {
            client.AddEntry(kDurableDatabase, bow);
          } catch (const Error& e) {
            failures.fetch_add(1);
            std::lock_guard lock(failure_mutex);
            failure = e.what();
            continue;
          }
          micros.push_back(std::chrono::duration<double, std::micro>(Clock::now() - start).count());
        }
        latencies.Add(micros);
      });
    }
    for (std::thread& worker : workers) worker.join();
    ++round;
  }
  if (failures.load() > 0) {
    state.SkipWithError((std::to_string(failures.load()) + " adds failed: " + failure).c_str());
    return;
  }
  latencies.Report(state);
  state.SetItemsProcessed(static_cast<std::int64_t>(state.iterations() * threads * per_thread));
  double words = 0;
  for (const BowVector& bow : real.source_vectors) words += bow.size();
  state.counters["words_per_add"] = words / static_cast<double>(real.source_vectors.size());
  state.SetLabel(std::string(SyncPolicyLabel(static_cast<SyncPolicy>(state.range(0)))) +
                 (state.range(2) == 1 ? ", shared client" : ", client per thread"));
}

void DurableArguments(benchmark::internal::Benchmark* benchmark) {
  benchmark->ArgNames({"policy", "clients", "shared"});
  for (const SyncPolicy policy :
       {SyncPolicy::kEveryWrite, SyncPolicy::kGroupCommit, SyncPolicy::kNone}) {
    for (const int clients : {1, 4, 16, 64}) {
      benchmark->Args({static_cast<int>(policy), clients, 0});
    }
  }
  for (const int clients : {4, 16, 64}) {
    benchmark->Args({static_cast<int>(SyncPolicy::kGroupCommit), clients, 1});
  }
}
BENCHMARK(BM_AddDurable)
    ->Apply(DurableArguments)
    ->Setup(StartDurableServer)
    ->Teardown(StopDurableServer)
    ->Iterations(1)
    ->UseRealTime()
    ->Unit(benchmark::kMillisecond);

// The in-memory part of an add, without RPC or log: kAddsPerIteration
// PlaceStore::Add calls of real image vectors from one thread, into a fresh
// database or one already holding range(0) entries. Its rate caps BM_AddDurable
// whatever the sync policy, as adds serialise on the database's write lock.
void BM_AddInProcess(benchmark::State& state) {
  const RealWords& real = Real();
  if (!real.missing.empty()) {
    state.SkipWithError(real.missing.c_str());
    return;
  }
  const auto prefill = static_cast<std::size_t>(state.range(0));
  std::size_t next = 0;
  for (auto _ : state) {
    state.PauseTiming();
    auto database =
        std::make_unique<PlaceStore>(real.vocabulary->checksum(), real.vocabulary->scoring());
    for (std::size_t e = 0; e < prefill; ++e) {
      database->Add(real.source_vectors[e % real.source_vectors.size()]);
    }
    state.ResumeTiming();
    for (std::size_t i = 0; i < kAddsPerIteration; ++i) {
      database->Add(real.source_vectors[next++ % real.source_vectors.size()]);
    }
    state.PauseTiming();
    database.reset();
    state.ResumeTiming();
  }
  state.SetItemsProcessed(static_cast<std::int64_t>(state.iterations() * kAddsPerIteration));
}
BENCHMARK(BM_AddInProcess)
    ->ArgName("prefill")
    ->Arg(0)
    ->Arg(10000)
    ->Iterations(3)
    ->UseRealTime()
    ->Unit(benchmark::kMillisecond);

}  // namespace
}  // namespace hbrb

BENCHMARK_MAIN();
