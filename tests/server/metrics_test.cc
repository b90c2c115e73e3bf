// What the server tells about itself: the Prometheus endpoint scraped over
// HTTP on loopback from an in-process server after real calls, the access
// log lines (captured from spdlog), the training jobs' log lines, and server
// reflection describing the health service.
#include "hbrb/server/metrics.h"

#include <google/protobuf/descriptor.pb.h>
#include <google/protobuf/io/coded_stream.h>
#include <google/protobuf/io/zero_copy_stream_impl_lite.h>
#include <google/protobuf/unknown_field_set.h>
#include <grpcpp/generic/generic_stub.h>
#include <grpcpp/grpcpp.h>
#include <gtest/gtest.h>
#include <httplib.h>
#include <spdlog/sinks/ostream_sink.h>
#include <spdlog/spdlog.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <map>
#include <memory>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "child_process.h"
#include "grpc/health/v1/health.grpc.pb.h"
#include "hbrb/core/vocabulary.h"
#include "hbrb/io/io.h"
#include "hbrb/server/auth.h"
#include "hbrb/server/server.h"
#include "hbrb/util/error.h"
#include "hbrb/v1/hbrb.grpc.pb.h"
#include "test_support.h"

namespace hbrb {
namespace {

using server::Server;
using server::ServerOptions;

VocabularyPtr TestVocabulary() {
  return Vocabulary::FromSpec(testing::RandomTreeSpec(6, 3, 11), "random tree");
}

std::unique_ptr<Server> StartServer(VocabularyPtr vocabulary, ServerOptions options,
                                    server::TrainerFunction trainer = {}) {
  options.listen = "127.0.0.1:0";
  auto server = std::make_unique<Server>(
      server::MakeServedVocabulary(std::move(vocabulary), VocabularyFormat::kNative, "test"),
      std::move(options), std::move(trainer));
  server->Start();
  return server;
}

std::shared_ptr<grpc::Channel> ChannelTo(const Server& server) {
  return grpc::CreateChannel("127.0.0.1:" + std::to_string(server.port()),
                             grpc::InsecureChannelCredentials());
}

template <typename Request, typename Response, typename Stub, typename Method>
grpc::StatusCode Call(Stub* stub, Method method, const Request& request) {
  grpc::ClientContext context;
  context.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(20));
  Response response;
  return ((*stub).*method)(&context, request, &response).error_code();
}

// One scrape, parsed: series (name plus labels, labels sorted) to value, and
// the series in the order they came.
struct Scrape {
  std::map<std::string, double> values;
  std::vector<std::pair<std::string, std::map<std::string, std::string>>> order;
  std::map<std::string, std::string> types;  // Family name -> # TYPE.

  // NaN when the series is absent.
  double Get(const std::string& name, const std::map<std::string, std::string>& labels = {}) const {
    const auto found = values.find(Key(name, labels));
    return found == values.end() ? std::nan("") : found->second;
  }
  static std::string Key(const std::string& name,
                         const std::map<std::string, std::string>& labels) {
    std::string key = name;
    for (const auto& [label, value] : labels) key += "|" + label + "=" + value;
    return key;
  }
};

// Parses the text exposition format 0.0.4; fails the test on a malformed line.
Scrape ParseExposition(const std::string& text) {
  Scrape scrape;
  std::istringstream lines(text);
  std::string line;
  while (std::getline(lines, line)) {
    if (line.empty()) continue;
    if (line.rfind("# TYPE ", 0) == 0) {
      const std::string rest = line.substr(7);
      const std::size_t space = rest.find(' ');
      scrape.types[rest.substr(0, space)] = rest.substr(space + 1);
      continue;
    }
    if (line[0] == '#') continue;
    std::size_t i = 0;
    while (i < line.size() && line[i] != '{' && line[i] != ' ') ++i;
    const std::string name = line.substr(0, i);
    std::map<std::string, std::string> labels;
    if (i < line.size() && line[i] == '{') {
      ++i;
      while (i < line.size() && line[i] != '}') {
        const std::size_t equals = line.find('=', i);
        EXPECT_NE(equals, std::string::npos) << line;
        if (equals == std::string::npos) return scrape;
        const std::string label = line.substr(i, equals - i);
        EXPECT_EQ(line[equals + 1], '"') << line;
        std::string value;
        std::size_t j = equals + 2;
        for (; j < line.size() && line[j] != '"'; ++j) {
          if (line[j] == '\\' && j + 1 < line.size()) {
            ++j;
            value += line[j] == 'n' ? '\n' : line[j];
          } else {
            value += line[j];
          }
        }
        labels[label] = value;
        i = j + 1;
        if (i < line.size() && line[i] == ',') ++i;
      }
      ++i;  // '}'
    }
    EXPECT_TRUE(i < line.size() && line[i] == ' ') << line;
    const std::string value_text = line.substr(i + 1);
    double value = 0;
    if (value_text == "+Inf") {
      value = INFINITY;
    } else {
      std::size_t used = 0;
      value = std::stod(value_text, &used);
      EXPECT_EQ(used, value_text.size()) << line;
    }
    const std::string key = Scrape::Key(name, labels);
    EXPECT_EQ(scrape.values.count(key), 0u) << "series twice: " << line;
    scrape.values[key] = value;
    scrape.order.emplace_back(name, labels);
  }
  return scrape;
}

std::string Fetch(int port, const std::string& path, int* status = nullptr) {
  httplib::Client http("127.0.0.1", port);
  http.set_read_timeout(10, 0);
  const httplib::Result result = http.Get(path.c_str());
  EXPECT_TRUE(result) << "GET " << path << " on port " << port << " failed";
  if (!result) return "";
  if (status != nullptr) *status = result->status;
  return result->body;
}

Scrape ScrapeMetrics(const Server& server) {
  EXPECT_GT(server.metrics_port(), 0);
  int status = 0;
  const std::string body = Fetch(server.metrics_port(), "/metrics", &status);
  EXPECT_EQ(status, 200);
  return ParseExposition(body);
}

// The (le, cumulative count) points of an unlabelled histogram, checked to be
// increasing in le and cumulative, ending with +Inf at its _count.
std::vector<std::pair<double, double>> HistogramBuckets(const Scrape& scrape,
                                                        const std::string& name) {
  std::vector<std::pair<double, double>> points;
  for (const auto& [sample, labels] : scrape.order) {
    if (sample != name + "_bucket") continue;
    const double le = labels.at("le") == "+Inf" ? INFINITY : std::stod(labels.at("le"));
    points.emplace_back(le, scrape.Get(sample, labels));
  }
  for (std::size_t i = 1; i < points.size(); ++i) {
    EXPECT_LT(points[i - 1].first, points[i].first) << name << ": le not increasing";
    EXPECT_LE(points[i - 1].second, points[i].second) << name << ": buckets not cumulative";
  }
  if (!points.empty()) {
    EXPECT_TRUE(std::isinf(points.back().first)) << name;
    EXPECT_EQ(points.back().second, scrape.Get(name + "_count")) << name;
  }
  return points;
}

// Every (method, code) series of hbrb_call_seconds: buckets cumulative in
// increasing `le`, ending with +Inf equal to _count, equal to hbrb_calls_total.
void ExpectConsistentHistograms(const Scrape& scrape) {
  std::map<std::pair<std::string, std::string>, std::vector<std::pair<double, double>>> buckets;
  for (const auto& [name, labels] : scrape.order) {
    if (name != "hbrb_call_seconds_bucket") continue;
    const double le = labels.at("le") == "+Inf" ? INFINITY : std::stod(labels.at("le"));
    buckets[{labels.at("method"), labels.at("code")}].emplace_back(le, scrape.Get(name, labels));
  }
  EXPECT_FALSE(buckets.empty());
  for (const auto& [series, points] : buckets) {
    SCOPED_TRACE(series.first + " " + series.second);
    ASSERT_FALSE(points.empty());
    for (std::size_t i = 1; i < points.size(); ++i) {
      EXPECT_LT(points[i - 1].first, points[i].first) << "le not increasing";
      EXPECT_LE(points[i - 1].second, points[i].second) << "buckets not cumulative";
    }
    EXPECT_TRUE(std::isinf(points.back().first));
    const std::map<std::string, std::string> labels = {{"method", series.first},
                                                       {"code", series.second}};
    EXPECT_EQ(points.back().second, scrape.Get("hbrb_call_seconds_count", labels));
    EXPECT_EQ(points.back().second, scrape.Get("hbrb_calls_total", labels));
    EXPECT_GE(scrape.Get("hbrb_call_seconds_sum", labels), 0.0);
  }
}

TEST(MetricsTest, TextExpositionEscapesLabelsAndRoundTripsValues) {
  server::PrometheusText text;
  text.Family("x_total", "counter", "A test family.");
  const std::string awkward = "a \"quoted\" back\\slash\nnewline";
  text.Sample("x_total", {{"label", awkward}, {"other", "plain"}}, 3);
  text.Sample("x_total", {{"label", "fraction"}}, 0.1 + 0.2);
  text.Sample("x_total", {{"label", "large"}}, 12345678901234.0);
  const Scrape scrape = ParseExposition(text.text());
  EXPECT_EQ(scrape.Get("x_total", {{"label", awkward}, {"other", "plain"}}), 3) << text.text();
  EXPECT_EQ(scrape.Get("x_total", {{"label", "fraction"}}), 0.1 + 0.2) << "not round-tripped";
  EXPECT_EQ(scrape.Get("x_total", {{"label", "large"}}), 12345678901234.0) << text.text();
  EXPECT_EQ(scrape.types.at("x_total"), "counter");
  EXPECT_EQ(std::count(text.text().begin(), text.text().end(), '\n'), 2 + 3)
      << "an unescaped newline: " << text.text();
}

TEST(MetricsTest, CountsEveryCallByMethodAndStatusName) {
  testing::TempDir dir;
  ServerOptions options;
  options.metrics_listen = "127.0.0.1:0";
  options.access_log = false;
  options.data_dir = (dir.path() / "data").string();
  VocabularyPtr vocabulary = TestVocabulary();
  auto server = StartServer(vocabulary, options);
  auto channel = ChannelTo(*server);
  auto vocabulary_stub = v1::VocabularyService::NewStub(channel);
  auto database_stub = v1::PlaceDatabaseService::NewStub(channel);
  using VS = v1::VocabularyService::Stub;
  using DS = v1::PlaceDatabaseService::Stub;

  v1::TransformRequest transform;
  transform.set_descriptors(std::string(
      reinterpret_cast<const char*>(testing::RandomDescriptors(50, 3).data()), 50 * 32));
  v1::TransformRequest torn;  // Not a whole number of descriptors.
  torn.set_descriptors(std::string(33, 'x'));
  for (int i = 0; i < 5; ++i) {
    EXPECT_EQ((Call<v1::TransformRequest, v1::TransformResponse>(vocabulary_stub.get(),
                                                                 &VS::Transform, transform)),
              grpc::StatusCode::OK);
  }
  for (int i = 0; i < 3; ++i) {
    EXPECT_EQ((Call<v1::TransformRequest, v1::TransformResponse>(vocabulary_stub.get(),
                                                                 &VS::Transform, torn)),
              grpc::StatusCode::INVALID_ARGUMENT);
  }
  v1::GetDatabaseRequest missing;
  missing.set_name("no-such-database");
  for (int i = 0; i < 2; ++i) {
    EXPECT_EQ((Call<v1::GetDatabaseRequest, v1::DatabaseInfo>(database_stub.get(), &DS::GetDatabase,
                                                              missing)),
              grpc::StatusCode::NOT_FOUND);
  }
  v1::CreateDatabaseRequest create;
  create.set_name("places");
  EXPECT_EQ((Call<v1::CreateDatabaseRequest, v1::DatabaseInfo>(database_stub.get(),
                                                               &DS::CreateDatabase, create)),
            grpc::StatusCode::OK);
  v1::AddEntryRequest add;
  add.set_database("places");
  for (int i = 0; i < 7; ++i) {
    add.set_descriptors(
        std::string(reinterpret_cast<const char*>(
                        testing::RandomDescriptors(20, 100 + static_cast<std::uint32_t>(i)).data()),
                    20 * 32));
    EXPECT_EQ(
        (Call<v1::AddEntryRequest, v1::AddEntryResponse>(database_stub.get(), &DS::AddEntry, add)),
        grpc::StatusCode::OK);
  }

  const Scrape scrape = ScrapeMetrics(*server);
  EXPECT_EQ(scrape.Get("hbrb_calls_total", {{"method", "Transform"}, {"code", "OK"}}), 5);
  EXPECT_EQ(scrape.Get("hbrb_calls_total", {{"method", "Transform"}, {"code", "INVALID_ARGUMENT"}}),
            3);
  EXPECT_EQ(scrape.Get("hbrb_calls_total", {{"method", "GetDatabase"}, {"code", "NOT_FOUND"}}), 2);
  EXPECT_EQ(scrape.Get("hbrb_calls_total", {{"method", "CreateDatabase"}, {"code", "OK"}}), 1);
  EXPECT_EQ(scrape.Get("hbrb_calls_total", {{"method", "AddEntry"}, {"code", "OK"}}), 7);
  double all_calls = 0;
  for (const auto& [name, labels] : scrape.order) {
    if (name == "hbrb_calls_total") all_calls += scrape.Get(name, labels);
  }
  EXPECT_EQ(all_calls, 5 + 3 + 2 + 1 + 7) << "a call counted that was not made";
  EXPECT_EQ(scrape.types.at("hbrb_calls_total"), "counter");
  EXPECT_EQ(scrape.types.at("hbrb_call_seconds"), "histogram");
  ExpectConsistentHistograms(scrape);

  EXPECT_EQ(scrape.Get("hbrb_databases"), 1);
  EXPECT_EQ(scrape.Get("hbrb_database_entries", {{"database", "places"}}), 7);
  EXPECT_EQ(scrape.Get("hbrb_database_entries_all"), 7);
  // Every acknowledged add was made durable by an fdatasync (group commit):
  // the create's record and the 7 adds', in batches that sum to them.
  EXPECT_EQ(scrape.types.at("hbrb_log_sync_seconds"), "histogram");
  EXPECT_EQ(scrape.types.at("hbrb_log_sync_batch_records"), "histogram");
  const std::vector<std::pair<double, double>> sync_seconds =
      HistogramBuckets(scrape, "hbrb_log_sync_seconds");
  const std::vector<std::pair<double, double>> sync_batches =
      HistogramBuckets(scrape, "hbrb_log_sync_batch_records");
  const double syncs = scrape.Get("hbrb_log_sync_seconds_count");
  EXPECT_GE(syncs, 1);
  EXPECT_LE(syncs, 8);
  EXPECT_GT(scrape.Get("hbrb_log_sync_seconds_sum"), 0);
  EXPECT_EQ(scrape.Get("hbrb_log_sync_batch_records_count"), syncs);
  EXPECT_GE(scrape.Get("hbrb_log_sync_batch_records_sum"), 7);
  EXPECT_LE(scrape.Get("hbrb_log_sync_batch_records_sum"), 8);
  ASSERT_FALSE(sync_seconds.empty());
  EXPECT_EQ(sync_seconds.back().second, syncs);
  ASSERT_FALSE(sync_batches.empty());
  EXPECT_EQ(sync_batches.back().second, syncs);
  // Batches of 0 records are syncs another sync had covered; at least one
  // sync made records durable.
  EXPECT_LT(sync_batches.front().second, syncs);

  char checksum[16];
  std::snprintf(checksum, sizeof(checksum), "%08x", vocabulary->checksum());
  EXPECT_EQ(scrape.Get("hbrb_vocabulary_info", {{"checksum", checksum}, {"format", "native"}}), 1);
  EXPECT_EQ(scrape.Get("hbrb_vocabulary_words"), static_cast<double>(vocabulary->num_words()));

  // More calls show up in the next scrape; scraping is not a call.
  EXPECT_EQ((Call<v1::TransformRequest, v1::TransformResponse>(vocabulary_stub.get(),
                                                               &VS::Transform, transform)),
            grpc::StatusCode::OK);
  const Scrape again = ScrapeMetrics(*server);
  EXPECT_EQ(again.Get("hbrb_calls_total", {{"method", "Transform"}, {"code", "OK"}}), 6);
  EXPECT_EQ(again.Get("hbrb_calls_total", {{"method", "AddEntry"}, {"code", "OK"}}), 7);
}

TEST(MetricsTest, DatabaseSeriesAreBoundedWhateverTheirNumber) {
  ServerOptions options;
  options.metrics_listen = "127.0.0.1:0";
  options.access_log = false;
  const std::size_t count = server::kMaxDatabasesInMetrics + 25;
  options.max_databases = count;
  VocabularyPtr vocabulary = TestVocabulary();
  auto server = StartServer(vocabulary, options);
  std::size_t entries = 0;
  for (std::size_t i = 0; i < count; ++i) {
    char name[32];
    std::snprintf(name, sizeof(name), "db-%05zu", i);
    auto store = server->databases().Create(name, vocabulary->checksum(), vocabulary->scoring());
    if (i % 100 == 0) {  // Some hold entries, before and after the cut.
      const std::vector<std::uint8_t> descriptors =
          testing::RandomDescriptors(10, static_cast<std::uint32_t>(i));
      BowVector bow;
      vocabulary->Transform(descriptors.data(), 10, &bow);
      ASSERT_FALSE(bow.empty());
      store->Add(std::move(bow), EntryMetadata{});
      ++entries;
    }
  }
  const Scrape scrape = ScrapeMetrics(*server);
  std::size_t named = 0;
  for (const auto& [name, labels] : scrape.order) named += name == "hbrb_database_entries";
  EXPECT_EQ(named, server::kMaxDatabasesInMetrics);
  EXPECT_EQ(scrape.Get("hbrb_databases"), static_cast<double>(count));
  EXPECT_EQ(scrape.Get("hbrb_database_entries_all"), static_cast<double>(entries));
  EXPECT_EQ(scrape.Get("hbrb_database_entries", {{"database", "db-00000"}}), 1);
  EXPECT_EQ(scrape.Get("hbrb_database_entries", {{"database", "db-00001"}}), 0);
  EXPECT_TRUE(std::isnan(scrape.Get("hbrb_database_entries", {{"database", "db-01010"}})))
      << "beyond the first " << server::kMaxDatabasesInMetrics << " by name";
}

TEST(MetricsTest, CountsCompactions) {
  testing::TempDir dir;
  ServerOptions options;
  options.metrics_listen = "127.0.0.1:0";
  options.access_log = false;
  options.data_dir = (dir.path() / "data").string();
  options.store.compact_log_bytes = 4096;  // The least: compactions after a few dozen adds.
  VocabularyPtr vocabulary = TestVocabulary();
  auto server = StartServer(vocabulary, options);
  EXPECT_EQ(ScrapeMetrics(*server).Get("hbrb_background_compactions_total"), 0);
  auto store =
      server->databases().Create("compacted", vocabulary->checksum(), vocabulary->scoring());
  for (std::uint32_t i = 0; i < 300; ++i) {
    const std::vector<std::uint8_t> descriptors = testing::RandomDescriptors(30, 70 + i);
    BowVector bow;
    vocabulary->Transform(descriptors.data(), 30, &bow);
    store->Add(std::move(bow), EntryMetadata{});
  }
  server->databases().resources()->WaitIdle();
  const double compactions = ScrapeMetrics(*server).Get("hbrb_background_compactions_total");
  EXPECT_GE(compactions, 1);
  EXPECT_EQ(compactions, static_cast<double>(server->databases().resources()->compactions()));
}

TEST(MetricsTest, EndpointAnswersOnlyMetricsAndStopsWithTheServer) {
  ServerOptions options;
  options.metrics_listen = "127.0.0.1:0";
  auto server = StartServer(TestVocabulary(), options);
  const int port = server->metrics_port();
  ASSERT_GT(port, 0);
  int status = 0;
  Fetch(port, "/elsewhere", &status);
  EXPECT_EQ(status, 404);
  server->Shutdown();
  httplib::Client http("127.0.0.1", port);
  http.set_connection_timeout(2, 0);
  EXPECT_FALSE(http.Get("/metrics")) << "the endpoint still answers after Shutdown";
}

TEST(MetricsTest, NoEndpointUnlessAsked) {
  auto server = StartServer(TestVocabulary(), ServerOptions{});
  EXPECT_EQ(server->metrics_port(), 0);
}

TEST(MetricsTest, BadOrTakenAddressesAreErrorsNamingTheFlag) {
  for (const std::string bad : {"9464", "127.0.0.1:", ":9464", "127.0.0.1:65536", "127.0.0.1:x"}) {
    ServerOptions options;
    options.metrics_listen = bad;
    std::string message;
    EXPECT_EQ(testing::ErrorCodeOf([&] { StartServer(TestVocabulary(), options); }, &message),
              ErrorCode::kInvalidArgument)
        << bad;
    EXPECT_NE(message.find("--metrics-listen"), std::string::npos) << message;
  }
  ServerOptions first_options;
  first_options.metrics_listen = "127.0.0.1:0";
  auto first = StartServer(TestVocabulary(), first_options);
  ServerOptions options;
  options.metrics_listen = "127.0.0.1:" + std::to_string(first->metrics_port());
  std::string message;
  EXPECT_EQ(testing::ErrorCodeOf([&] { StartServer(TestVocabulary(), options); }, &message),
            ErrorCode::kIo);
  EXPECT_NE(message.find("--metrics-listen"), std::string::npos) << message;
  // The first one still answers.
  EXPECT_EQ(ScrapeMetrics(*first).Get("hbrb_databases"), 0);
}

// Captures what spdlog's default logger writes while it lives.
class LogCapture {
 public:
  LogCapture() : previous_(spdlog::default_logger()) {
    auto sink = std::make_shared<spdlog::sinks::ostream_sink_mt>(stream_);
    sink->set_pattern("%l %v");
    auto logger = std::make_shared<spdlog::logger>("capture", sink);
    logger->set_level(spdlog::level::info);
    logger->flush_on(spdlog::level::trace);
    spdlog::set_default_logger(logger);
  }
  ~LogCapture() { spdlog::set_default_logger(previous_); }
  // Read once the server has shut down (the sink writes without this lock).
  std::string text() {
    spdlog::default_logger()->flush();
    return stream_.str();
  }

 private:
  std::shared_ptr<spdlog::logger> previous_;
  std::ostringstream stream_;
};

std::vector<std::string> LinesWith(const std::string& text, const std::string& needle) {
  std::vector<std::string> lines;
  std::istringstream in(text);
  std::string line;
  while (std::getline(in, line)) {
    if (line.find(needle) != std::string::npos) lines.push_back(line);
  }
  return lines;
}

// Info, a GetDatabase that fails and a health check; returns the bytes of
// Info's response and of GetDatabase's request.
std::pair<std::size_t, std::size_t> MakeAccessLoggedCalls(const Server& server) {
  auto channel = ChannelTo(server);
  auto vocabulary_stub = v1::VocabularyService::NewStub(channel);
  auto database_stub = v1::PlaceDatabaseService::NewStub(channel);
  grpc::ClientContext info_context;
  v1::InfoResponse info;
  EXPECT_TRUE(vocabulary_stub->Info(&info_context, v1::InfoRequest(), &info).ok());
  v1::GetDatabaseRequest missing;
  missing.set_name("absent-db");
  EXPECT_EQ((Call<v1::GetDatabaseRequest, v1::DatabaseInfo>(
                database_stub.get(), &v1::PlaceDatabaseService::Stub::GetDatabase, missing)),
            grpc::StatusCode::NOT_FOUND);
  grpc::ClientContext health_context;
  grpc::health::v1::HealthCheckResponse health;
  const grpc::Status health_status = grpc::health::v1::Health::NewStub(channel)->Check(
      &health_context, grpc::health::v1::HealthCheckRequest(), &health);
  EXPECT_TRUE(health_status.ok()) << health_status.error_message();
  EXPECT_EQ(health.status(), grpc::health::v1::HealthCheckResponse::SERVING);
  return {info.ByteSizeLong(), missing.ByteSizeLong()};
}

TEST(AccessLogTest, OneInfoLinePerCallWithTheStatusNameAndBytes) {
  LogCapture capture;
  auto server = StartServer(TestVocabulary(), ServerOptions{});
  const auto [info_bytes, get_bytes] = MakeAccessLoggedCalls(*server);
  server->Shutdown();
  const std::string text = capture.text();
  const std::vector<std::string> calls = LinesWith(text, "call ");
  ASSERT_EQ(calls.size(), 3u) << text;
  EXPECT_EQ(calls[0].rfind("info call Info from ipv4:127.0.0.1:", 0), 0u) << calls[0];
  EXPECT_NE(calls[0].find(": OK in "), std::string::npos) << calls[0];
  EXPECT_NE(calls[0].find(" ms, 0 -> " + std::to_string(info_bytes) + " bytes"), std::string::npos)
      << calls[0];
  EXPECT_GT(info_bytes, 0u);
  EXPECT_EQ(calls[1].rfind("info call GetDatabase from ipv4:127.0.0.1:", 0), 0u) << calls[1];
  EXPECT_NE(calls[1].find(": NOT_FOUND in "), std::string::npos) << calls[1];
  EXPECT_NE(calls[1].find(" ms, " + std::to_string(get_bytes) + " -> 0 bytes: "), std::string::npos)
      << calls[1];
  EXPECT_NE(calls[1].find("absent-db"), std::string::npos) << "the status message: " << calls[1];
  // gRPC's own health service, by its full name.
  EXPECT_EQ(calls[2].rfind("info call grpc.health.v1.Health/Check from ipv4:127.0.0.1:", 0), 0u)
      << calls[2];
  EXPECT_NE(calls[2].find(": OK in "), std::string::npos) << calls[2];
}

TEST(AccessLogTest, AStreamsLineSumsItsMessages) {
  LogCapture capture;
  auto server = StartServer(TestVocabulary(), ServerOptions{});
  auto stub = v1::VocabularyService::NewStub(ChannelTo(*server));
  grpc::ClientContext context;
  context.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(20));
  auto stream = stub->TransformStream(&context);
  std::size_t sent = 0;
  std::size_t received = 0;
  for (std::uint32_t i = 0; i < 3; ++i) {
    v1::TransformRequest request;
    const std::vector<std::uint8_t> descriptors = testing::RandomDescriptors(10 + 7 * i, 40 + i);
    request.set_descriptors(std::string(descriptors.begin(), descriptors.end()));
    request.set_frame_id(i + 1);
    ASSERT_TRUE(stream->Write(request));
    sent += request.ByteSizeLong();
    v1::TransformResponse response;
    ASSERT_TRUE(stream->Read(&response));
    EXPECT_EQ(response.frame_id(), i + 1);
    received += response.ByteSizeLong();
  }
  stream->WritesDone();
  const grpc::Status status = stream->Finish();
  ASSERT_TRUE(status.ok()) << status.error_message();
  server->Shutdown();
  const std::vector<std::string> calls = LinesWith(capture.text(), "call TransformStream ");
  ASSERT_EQ(calls.size(), 1u) << capture.text();
  EXPECT_NE(calls[0].find(": OK in "), std::string::npos) << calls[0];
  EXPECT_NE(
      calls[0].find(" ms, " + std::to_string(sent) + " -> " + std::to_string(received) + " bytes"),
      std::string::npos)
      << calls[0];
}

TEST(AccessLogTest, CallsRefusedAtTheMetadataStageAreCountedAndLogged) {
  LogCapture capture;
  ServerOptions options;
  options.metrics_listen = "127.0.0.1:0";
  options.tokens = server::TokenTable::Parse("reader-token read\n", "test tokens");
  auto server = StartServer(TestVocabulary(), options);
  auto stub = v1::VocabularyService::NewStub(ChannelTo(*server));
  for (const char* token : {"", "wrong-token", "reader-token"}) {
    grpc::ClientContext context;
    if (*token != '\0') context.AddMetadata("authorization", std::string("Bearer ") + token);
    v1::InfoResponse response;
    const grpc::StatusCode code = stub->Info(&context, v1::InfoRequest(), &response).error_code();
    EXPECT_EQ(code, std::string(token) == "reader-token" ? grpc::StatusCode::OK
                                                         : grpc::StatusCode::UNAUTHENTICATED)
        << token;
  }
  const Scrape scrape = ScrapeMetrics(*server);
  server->Shutdown();
  EXPECT_EQ(scrape.Get("hbrb_calls_total", {{"method", "Info"}, {"code", "UNAUTHENTICATED"}}), 2);
  EXPECT_EQ(scrape.Get("hbrb_calls_total", {{"method", "Info"}, {"code", "OK"}}), 1);
  const std::string text = capture.text();
  const std::vector<std::string> refused =
      LinesWith(text, "call hbrb.v1.VocabularyService/Info: UNAUTHENTICATED at the metadata stage");
  EXPECT_EQ(refused.size(), 2u) << text;
  for (const std::string& line : refused) {
    EXPECT_EQ(line.find("wrong-token"), std::string::npos) << "a token in the log: " << line;
  }
  EXPECT_EQ(LinesWith(text, "call Info from ").size(), 1u) << text;
}

TEST(AccessLogTest, OffWritesNoCallLines) {
  LogCapture capture;
  ServerOptions options;
  options.access_log = false;
  options.metrics_listen = "127.0.0.1:0";  // Logs a line: the capture works.
  auto server = StartServer(TestVocabulary(), options);
  MakeAccessLoggedCalls(*server);
  server->Shutdown();
  const std::string text = capture.text();
  EXPECT_TRUE(LinesWith(text, "call ").empty()) << text;
  EXPECT_EQ(LinesWith(text, "info metrics on 127.0.0.1:").size(), 1u) << text;
}

TEST(AccessLogTest, TrainingJobsAreLoggedAndCounted) {
  LogCapture capture;
  // The first job blocks until cancelled; the second waits behind it and is
  // cancelled while queued; the third trains.
  server::TrainerFunction trainer = [&](TrainingSet, const TrainingJobOptions& options,
                                        const server::JobProgress&,
                                        const server::JobCancelled& cancelled) -> VocabularyPtr {
    if (options.seed == 1) {
      while (!cancelled()) std::this_thread::sleep_for(std::chrono::milliseconds(2));
      throw Error(ErrorCode::kCancelled, "cancelled");
    }
    return Vocabulary::FromSpec(testing::RandomTreeSpec(options.k, options.L, 5), "trained");
  };
  ServerOptions options;
  options.metrics_listen = "127.0.0.1:0";
  auto server = StartServer(TestVocabulary(), options, trainer);
  auto submit = [&](std::uint64_t seed) {
    TrainingSet data;
    const std::vector<std::uint8_t> descriptors = testing::RandomDescriptors(40, 9);
    data.AddImage(descriptors.data(), 40);
    TrainingJobOptions job;
    job.k = 3;
    job.L = 2;
    job.seed = seed;
    return server->jobs().Submit(std::move(data), job);
  };
  const std::string blocking = submit(1);
  while (server->jobs().Status(blocking).state != JobState::kRunning) {
    std::this_thread::sleep_for(std::chrono::milliseconds(2));
  }
  const std::string queued = submit(2);
  server->jobs().Cancel(queued);
  server->jobs().Cancel(blocking);
  const std::string trained = submit(3);
  while (!IsFinal(server->jobs().Status(trained).state)) {
    std::this_thread::sleep_for(std::chrono::milliseconds(2));
  }
  while (!IsFinal(server->jobs().Status(blocking).state)) {
    std::this_thread::sleep_for(std::chrono::milliseconds(2));
  }
  const Scrape scrape = ScrapeMetrics(*server);
  server->Shutdown();
  const std::string text = capture.text();
  EXPECT_EQ(LinesWith(text, "training " + blocking + " started").size(), 1u) << text;
  EXPECT_EQ(LinesWith(text, "training " + blocking + ": cancel requested").size(), 1u) << text;
  EXPECT_EQ(LinesWith(text, "training " + blocking + " cancelled").size(), 1u) << text;
  EXPECT_EQ(LinesWith(text, "training " + queued + " cancelled while queued").size(), 1u) << text;
  EXPECT_TRUE(LinesWith(text, "training " + queued + " started").empty()) << text;
  EXPECT_EQ(LinesWith(text, "training " + trained + " queued").size(), 1u) << text;
  EXPECT_EQ(LinesWith(text, "training " + trained + " started").size(), 1u) << text;
  EXPECT_EQ(LinesWith(text, "training " + trained + " done").size(), 1u) << text;

  EXPECT_EQ(scrape.Get("hbrb_training_jobs_ended_total", {{"state", "JOB_STATE_CANCELLED"}}), 2);
  EXPECT_EQ(scrape.Get("hbrb_training_jobs_ended_total", {{"state", "JOB_STATE_SUCCEEDED"}}), 1);
  EXPECT_EQ(scrape.Get("hbrb_training_jobs_ended_total", {{"state", "JOB_STATE_FAILED"}}), 0);
  EXPECT_EQ(scrape.Get("hbrb_training_jobs", {{"state", "JOB_STATE_CANCELLED"}}), 2);
  EXPECT_EQ(scrape.Get("hbrb_training_jobs", {{"state", "JOB_STATE_SUCCEEDED"}}), 1);
  EXPECT_EQ(scrape.Get("hbrb_training_jobs", {{"state", "JOB_STATE_RUNNING"}}), 0);
}

// --- Server reflection (grpc.reflection.v1alpha), spoken with a generic stub:
// Debian's gRPC ships no reflection client. Request: host = 1,
// file_containing_symbol = 4, list_services = 7. Response:
// file_descriptor_response = 4 (repeated bytes file_descriptor_proto = 1),
// list_services_response = 6 (repeated ServiceResponse service = 1, its
// name = 1), error_response = 7.

std::string ReflectionRequest(int field, const std::string& value) {
  std::string bytes;
  {
    google::protobuf::io::StringOutputStream stream(&bytes);
    google::protobuf::io::CodedOutputStream out(&stream);
    out.WriteTag(static_cast<std::uint32_t>(field << 3 | 2));
    out.WriteVarint32(static_cast<std::uint32_t>(value.size()));
    out.WriteString(value);
  }
  return bytes;
}

// Sends one request on the reflection stream; returns the response's bytes.
std::string AskReflection(const Server& server, const std::string& request) {
  grpc::GenericStub stub(ChannelTo(server));
  grpc::CompletionQueue queue;
  grpc::ClientContext context;
  context.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(20));
  auto call = stub.PrepareCall(&context,
                               "/grpc.reflection.v1alpha.ServerReflection/"
                               "ServerReflectionInfo",
                               &queue);
  void* tag = nullptr;
  bool ok = false;
  auto next = [&](std::intptr_t expected) {
    EXPECT_TRUE(queue.Next(&tag, &ok));
    EXPECT_EQ(reinterpret_cast<std::intptr_t>(tag), expected);
    return ok;
  };
  call->StartCall(reinterpret_cast<void*>(1));
  EXPECT_TRUE(next(1));
  grpc::Slice slice(request);
  grpc::ByteBuffer out(&slice, 1);
  call->Write(out, reinterpret_cast<void*>(2));
  EXPECT_TRUE(next(2));
  grpc::ByteBuffer in;
  call->Read(&in, reinterpret_cast<void*>(3));
  const bool read = next(3);
  call->WritesDone(reinterpret_cast<void*>(4));
  next(4);
  grpc::Status status;
  call->Finish(&status, reinterpret_cast<void*>(5));
  next(5);
  EXPECT_TRUE(status.ok()) << status.error_message();
  if (!read) return "";
  std::vector<grpc::Slice> slices;
  EXPECT_TRUE(in.Dump(&slices).ok());
  std::string bytes;
  for (const grpc::Slice& s : slices) {
    bytes.append(reinterpret_cast<const char*>(s.begin()), s.size());
  }
  return bytes;
}

std::vector<std::string> NestedStrings(const google::protobuf::UnknownFieldSet& fields, int outer,
                                       int inner) {
  std::vector<std::string> values;
  for (int i = 0; i < fields.field_count(); ++i) {
    if (fields.field(i).number() != outer) continue;
    google::protobuf::UnknownFieldSet nested;
    EXPECT_TRUE(nested.ParseFromString(fields.field(i).length_delimited()));
    for (int j = 0; j < nested.field_count(); ++j) {
      if (nested.field(j).number() == inner) values.push_back(nested.field(j).length_delimited());
    }
  }
  return values;
}

TEST(ReflectionTest, ListsAndDescribesTheHealthService) {
  auto server = StartServer(TestVocabulary(), ServerOptions{});

  google::protobuf::UnknownFieldSet listed;
  ASSERT_TRUE(listed.ParseFromString(AskReflection(*server, ReflectionRequest(7, ""))));
  std::vector<std::string> services;
  for (const std::string& service : NestedStrings(listed, 6, 1)) {
    google::protobuf::UnknownFieldSet entry;
    ASSERT_TRUE(entry.ParseFromString(service));
    for (int i = 0; i < entry.field_count(); ++i) {
      if (entry.field(i).number() == 1) services.push_back(entry.field(i).length_delimited());
    }
  }
  auto has = [&](const std::string& name) {
    return std::find(services.begin(), services.end(), name) != services.end();
  };
  EXPECT_TRUE(has("grpc.health.v1.Health")) << ::testing::PrintToString(services);
  EXPECT_TRUE(has("hbrb.v1.VocabularyService")) << ::testing::PrintToString(services);
  EXPECT_TRUE(has("hbrb.v1.PlaceDatabaseService")) << ::testing::PrintToString(services);
  EXPECT_TRUE(has("hbrb.v1.TrainingService")) << ::testing::PrintToString(services);
  EXPECT_TRUE(has("hbrb.v1.KeyFrameDatabaseService")) << ::testing::PrintToString(services);
  EXPECT_TRUE(has("grpc.reflection.v1alpha.ServerReflection"))
      << ::testing::PrintToString(services);

  // grpcurl's `describe grpc.health.v1.Health`: the file declaring the symbol.
  google::protobuf::UnknownFieldSet described;
  ASSERT_TRUE(described.ParseFromString(
      AskReflection(*server, ReflectionRequest(4, "grpc.health.v1.Health"))));
  const std::vector<std::string> files = NestedStrings(described, 4, 1);
  ASSERT_FALSE(files.empty()) << "no file descriptor for grpc.health.v1.Health (error response: "
                              << NestedStrings(described, 7, 2).size() << " messages)";
  google::protobuf::FileDescriptorProto file;
  ASSERT_TRUE(file.ParseFromString(files[0]));
  EXPECT_EQ(file.package(), "grpc.health.v1");
  const google::protobuf::ServiceDescriptorProto* health = nullptr;
  for (const auto& service : file.service()) {
    if (service.name() == "Health") health = &service;
  }
  ASSERT_NE(health, nullptr) << file.DebugString();
  std::vector<std::string> methods;
  for (const auto& method : health->method()) methods.push_back(method.name());
  EXPECT_NE(std::find(methods.begin(), methods.end(), "Check"), methods.end());
  EXPECT_NE(std::find(methods.begin(), methods.end(), "Watch"), methods.end());
}

// A real hbrb_server whose stdout nobody reads (a log shipper that stopped,
// a pipe left full) answers every call: its lines wait in the log's queue,
// the oldest dropped past it and counted, and it still stops cleanly.
TEST(LogQueue, AnUnreadOutputNeverHoldsACall) {
  testing::TempDir dir;
  const VocabularyPtr vocabulary = Vocabulary::FromSpec(testing::RandomTreeSpec(8, 3, 5), "random");
  const std::string vocab = (dir.path() / "vocab.hbrb").string();
  SaveVocabulary(*vocabulary, vocab, VocabularyFormat::kNative);
  testing::ChildProcess server({testing::ProgramPath("hbrb_server"), "--vocab", vocab, "--listen",
                                "127.0.0.1:0", "--data-dir", (dir.path() / "data").string(),
                                "--log-level", "info", "--access-log", "on", "--metrics-listen",
                                "127.0.0.1:0"});
  const std::string metrics_port = server.ReadUntil("metrics on 127.0.0.1:", " (GET");
  const std::string port = server.ReadUntil("(port ", ")");
  ASSERT_FALSE(metrics_port.empty());
  ASSERT_FALSE(port.empty());
  // From here on nothing reads the pipe. Each call writes an access line of
  // about 100 bytes: the pipe (64 KiB) and the queue (8192 lines) fill long
  // before the last call.
  auto channel = grpc::CreateChannel("127.0.0.1:" + port, grpc::InsecureChannelCredentials());
  constexpr int kThreads = 4;
  constexpr int kCallsPerThread = 4000;
  std::atomic<int> answered{0};
  std::vector<std::thread> clients;
  for (int t = 0; t < kThreads; ++t) {
    clients.emplace_back([&, t] {
      auto stub = v1::VocabularyService::NewStub(channel);
      const std::vector<std::uint8_t> descriptor =
          testing::RandomDescriptors(1, static_cast<std::uint32_t>(t));
      v1::TransformRequest request;
      request.set_descriptors(descriptor.data(), descriptor.size());
      for (int i = 0; i < kCallsPerThread; ++i) {
        grpc::ClientContext context;
        context.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(10));
        v1::TransformResponse response;
        const grpc::Status status = stub->Transform(&context, request, &response);
        if (!status.ok()) {
          ADD_FAILURE() << "call " << i << " of client " << t << ": " << status.error_message();
          return;
        }
        answered.fetch_add(1);
      }
    });
  }
  for (std::thread& client : clients) client.join();
  EXPECT_EQ(answered.load(), kThreads * kCallsPerThread);
  int status = 0;
  const Scrape scrape = ParseExposition(Fetch(std::stoi(metrics_port), "/metrics", &status));
  EXPECT_EQ(status, 200);
  ASSERT_EQ(scrape.values.count("hbrb_log_lines_dropped_total"), 1u);
  EXPECT_GT(scrape.values.at("hbrb_log_lines_dropped_total"), 0);
  // Still unread: the shutdown cannot write its lines and does not wait for them.
  server.Signal(SIGTERM);
  EXPECT_EQ(server.Wait(), 0);
  // What was written is whole lines, the first access lines among them.
  const std::string output = server.RestOfOutput();
  EXPECT_NE(output.find("call Transform from "), std::string::npos);
}

}  // namespace
}  // namespace hbrb
