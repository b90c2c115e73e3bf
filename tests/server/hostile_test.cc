// Hostile clients: requests built to exhaust the server's threads, memory or
// locks, or to make it echo huge input, against real servers on loopback (in
// process, and one real hbrb_server process). Every test checks the status
// the attack gets and that the server still answers afterwards; the suite
// reads the resident memory and thread count from /proc before and after and
// checks they stay bounded.
#include <fcntl.h>
#include <grpcpp/grpcpp.h>
#include <gtest/gtest.h>
#include <malloc.h>
#include <signal.h>
#include <sys/stat.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <climits>
#include <cstdint>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <random>
#include <sstream>
#include <string>
#include <system_error>
#include <thread>
#include <vector>

#include "child_process.h"
#include "grpc/health/v1/health.grpc.pb.h"
#include "hbrb/client/client.h"
#include "hbrb/io/io.h"
#include "hbrb/rpc/convert.h"
#include "hbrb/server/server.h"
#include "hbrb/util/error.h"
#include "hbrb/v1/hbrb.grpc.pb.h"
#include "service_test_util.h"
#include "test_support.h"

namespace hbrb {
namespace {

using Clock = std::chrono::steady_clock;
using server::Server;
using server::ServerOptions;

// VmRSS, VmHWM (KiB) and Threads of /proc/<pid>/status ("self" for this process).
struct ProcFigures {
  long rss_kib = 0;
  long peak_rss_kib = 0;  // VmHWM: the most resident since the process started.
  long threads = 0;
};

ProcFigures ReadProc(const std::string& pid = "self") {
  // Memory this process freed (the clients' request buffers) goes back to
  // the system before it is measured: what counts is what is still held.
  if (pid == "self") malloc_trim(0);
  ProcFigures figures;
  std::ifstream in("/proc/" + pid + "/status");
  std::string line;
  while (std::getline(in, line)) {
    std::istringstream fields(line);
    std::string key;
    long value = 0;
    fields >> key >> value;
    if (key == "VmRSS:") figures.rss_kib = value;
    if (key == "VmHWM:") figures.peak_rss_kib = value;
    if (key == "Threads:") figures.threads = value;
  }
  return figures;
}

void Print(const std::string& what, const ProcFigures& figures) {
  std::cout << "[hostile] " << what << ": VmRSS " << figures.rss_kib / 1024 << " MiB, Threads "
            << figures.threads << std::endl;
}

// A fake trainer: a small random vocabulary, or whatever `behaviour` does.
server::TrainerFunction FakeTrainer(std::function<void(int job)> behaviour = {}) {
  auto jobs = std::make_shared<std::atomic<int>>(0);
  return [jobs, behaviour](TrainingSet, const TrainingJobOptions&, const server::JobProgress&,
                           const server::JobCancelled&) -> VocabularyPtr {
    const int job = (*jobs)++;
    if (behaviour) behaviour(job);
    return Vocabulary::FromSpec(testing::RandomTreeSpec(3, 2, 100 + static_cast<unsigned>(job)),
                                "fake");
  };
}

std::unique_ptr<Server> StartServer(ServerOptions options,
                                    server::TrainerFunction trainer = FakeTrainer(),
                                    VocabularyPtr vocabulary = nullptr) {
  if (options.listen == "127.0.0.1:50051") options.listen = "127.0.0.1:0";
  if (!vocabulary) vocabulary = Vocabulary::FromSpec(testing::RandomTreeSpec(5, 2, 3), "random");
  auto server = std::make_unique<Server>(
      server::MakeServedVocabulary(vocabulary, VocabularyFormat::kNative, "test"),
      std::move(options), std::move(trainer));
  server->Start();
  return server;
}

std::shared_ptr<grpc::Channel> ChannelTo(int port) {
  grpc::ChannelArguments args;
  args.SetMaxSendMessageSize(128 << 20);
  args.SetMaxReceiveMessageSize(128 << 20);
  return grpc::CreateCustomChannel("127.0.0.1:" + std::to_string(port),
                                   grpc::InsecureChannelCredentials(), args);
}

void SetDeadline(grpc::ClientContext* context, std::chrono::milliseconds deadline) {
  context->set_deadline(std::chrono::system_clock::now() + deadline);
}

// The server answers Info.
bool Answers(int port, const std::string& token = "") {
  auto stub = v1::VocabularyService::NewStub(ChannelTo(port));
  grpc::ClientContext context;
  SetDeadline(&context, std::chrono::milliseconds(5000));
  if (!token.empty()) context.AddMetadata("authorization", "Bearer " + token);
  v1::InfoRequest request;
  v1::InfoResponse response;
  return stub->Info(&context, request, &response).ok();
}

// Uploads `images` (in messages of `per_message`) with `options`.
grpc::Status Upload(int port, const v1::TrainOptions& options,
                    const std::vector<std::string>& images, std::size_t per_message,
                    std::string* job_id = nullptr) {
  auto stub = v1::TrainingService::NewStub(ChannelTo(port));
  grpc::ClientContext context;
  SetDeadline(&context, std::chrono::milliseconds(30000));
  v1::UploadTrainingResponse response;
  auto writer = stub->UploadTraining(&context, &response);
  v1::UploadTrainingRequest request;
  *request.mutable_options() = options;
  std::size_t in_message = 0;
  for (const std::string& image : images) {
    request.add_images(image);
    if (++in_message == per_message) {
      if (!writer->Write(request)) break;
      request.Clear();
      in_message = 0;
    }
  }
  if (in_message > 0 || request.has_options()) writer->Write(request);
  writer->WritesDone();
  grpc::Status status = writer->Finish();
  if (job_id != nullptr) *job_id = response.job_id();
  return status;
}

v1::TrainOptions TrainOptionsProto(std::uint32_t threads = 0) {
  v1::TrainOptions options;
  options.set_k(3);
  options.set_l(2);
  options.set_threads(threads);
  return options;
}

std::string DescriptorBytes(std::size_t n, std::uint32_t seed) {
  const std::vector<std::uint8_t> bytes = testing::RandomDescriptors(n, seed);
  return std::string(bytes.begin(), bytes.end());
}

v1::JobStatus WaitForJob(int port, const std::string& job_id) {
  auto stub = v1::TrainingService::NewStub(ChannelTo(port));
  const auto until = Clock::now() + std::chrono::seconds(30);
  v1::JobStatus status;
  while (Clock::now() < until) {
    grpc::ClientContext context;
    v1::JobRequest request;
    request.set_job_id(job_id);
    if (stub->GetJob(&context, request, &status).ok() &&
        (status.state() == v1::JOB_STATE_SUCCEEDED || status.state() == v1::JOB_STATE_FAILED ||
         status.state() == v1::JOB_STATE_CANCELLED)) {
      return status;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  return status;
}

bool Contains(const std::string& text, const std::string& part) {
  return text.find(part) != std::string::npos;
}

class HostileTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    suite_before_ = ReadProc();
    Print("suite start", suite_before_);
  }
  static void TearDownTestSuite() {
    const ProcFigures after = ReadProc();
    Print("suite end", after);
    // Every server is gone: threads are back near the start; memory did not
    // keep what the attacks sent (over 1 GiB in all). The last test's clients
    // (in this process) leave gRPC's buffers of their 60 MiB request behind:
    // the bound is that of the clients; the server process is checked there.
    EXPECT_LE(after.threads, suite_before_.threads + 8);
    EXPECT_LE(after.rss_kib, suite_before_.rss_kib + 384 * 1024);
  }
  void SetUp() override { before_ = ReadProc(); }
  void TearDown() override {
    const ProcFigures after = ReadProc();
    Print(std::string(::testing::UnitTest::GetInstance()->current_test_info()->name()) + " before",
          before_);
    Print(std::string(::testing::UnitTest::GetInstance()->current_test_info()->name()) + " after",
          after);
    EXPECT_LE(after.threads, before_.threads + 8);
    EXPECT_LE(after.rss_kib, before_.rss_kib + 384 * 1024);
  }

  ProcFigures before_;
  static ProcFigures suite_before_;
};
ProcFigures HostileTest::suite_before_;

// 1. TrainOptions.threads is capped by the server's budget.
TEST_F(HostileTest, TrainThreadsAboveTheCapAreRefused) {
  ServerOptions options;
  options.max_train_threads = 4;
  auto server = StartServer(options);
  const ProcFigures start = ReadProc();
  const std::vector<std::string> images = {DescriptorBytes(50, 1)};
  const grpc::Status refused = Upload(server->port(), TrainOptionsProto(300), images, 1);
  EXPECT_EQ(refused.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_TRUE(Contains(refused.error_message(), "options.threads")) << refused.error_message();
  EXPECT_TRUE(Contains(refused.error_message(), "cap of 4")) << refused.error_message();
  std::string job;
  EXPECT_TRUE(Upload(server->port(), TrainOptionsProto(4), images, 1, &job).ok());
  EXPECT_EQ(WaitForJob(server->port(), job).state(), v1::JOB_STATE_SUCCEEDED);
  const ProcFigures end = ReadProc();
  Print("threads=300 refused, server", end);
  EXPECT_LE(end.threads, start.threads + 8);
  EXPECT_TRUE(Answers(server->port()));
}

// 1. A job whose threads cannot be created fails alone; later jobs run and
// shutdown completes.
TEST_F(HostileTest, ThreadCreationFailureFailsOnlyThatJob) {
  auto server = StartServer(ServerOptions{}, FakeTrainer([](int job) {
                              if (job == 0) {
                                throw std::system_error(
                                    std::make_error_code(std::errc::resource_unavailable_try_again),
                                    "thread constructor failed");
                              }
                            }));
  const std::vector<std::string> images = {DescriptorBytes(50, 2)};
  std::string first, second;
  ASSERT_TRUE(Upload(server->port(), TrainOptionsProto(), images, 1, &first).ok());
  const v1::JobStatus failed = WaitForJob(server->port(), first);
  EXPECT_EQ(failed.state(), v1::JOB_STATE_FAILED);
  EXPECT_TRUE(Contains(failed.message(), "could not start the training threads"))
      << failed.message();
  ASSERT_TRUE(Upload(server->port(), TrainOptionsProto(), images, 1, &second).ok());
  EXPECT_EQ(WaitForJob(server->port(), second).state(), v1::JOB_STATE_SUCCEEDED);
  EXPECT_TRUE(Answers(server->port()));
  const auto start = Clock::now();
  server->Shutdown(std::chrono::milliseconds(1000));
  server.reset();
  EXPECT_LT(Clock::now() - start, std::chrono::seconds(10));
}

// 2. Loop options out of range: INVALID_ARGUMENT naming the field and its
// bound, before any database lookup or lock.
TEST_F(HostileTest, LoopOptionsOutOfRangeAreInvalidArgument) {
  auto server = StartServer(ServerOptions{});
  auto stub = v1::PlaceDatabaseService::NewStub(ChannelTo(server->port()));
  {
    grpc::ClientContext context;
    v1::CreateDatabaseRequest request;
    request.set_name("loops");
    v1::DatabaseInfo info;
    ASSERT_TRUE(stub->CreateDatabase(&context, request, &info).ok());
  }
  struct Case {
    std::function<void(v1::LoopOptions*)> set;
    std::string field;
    std::string bound;
  };
  const std::vector<Case> cases = {
      {[](v1::LoopOptions* o) { o->mutable_max_results()->set_value(std::uint64_t{1} << 63); },
       "max_results", "10000"},
      {[](v1::LoopOptions* o) { o->mutable_max_results()->set_value(UINT64_MAX); }, "max_results",
       "10000"},
      {[](v1::LoopOptions* o) { o->mutable_max_results()->set_value(0); }, "max_results", "1"},
      {[](v1::LoopOptions* o) {
         o->mutable_geometry()->mutable_orientation_bins()->set_value(361);
       },
       "orientation_bins", "360"},
      {[](v1::LoopOptions* o) {
         o->mutable_geometry()->mutable_orientation_bins()->set_value(INT_MIN);
       },
       "orientation_bins", "360"},
      {[](v1::LoopOptions* o) {
         o->mutable_geometry()->mutable_ransac_max_iterations()->set_value(10001);
       },
       "ransac_max_iterations", "10000"},
      {[](v1::LoopOptions* o) {
         o->mutable_geometry()->mutable_ransac_max_iterations()->set_value(INT_MIN);
       },
       "ransac_max_iterations", "10000"},
      {[](v1::LoopOptions* o) { o->mutable_geometry()->mutable_levelsup()->set_value(INT_MIN); },
       "levelsup", "10"},
      {[](v1::LoopOptions* o) { o->mutable_geometry()->mutable_levelsup()->set_value(INT_MAX); },
       "levelsup", "10"},
      {[](v1::LoopOptions* o) { o->mutable_temporal_consistency()->set_value(INT_MIN); },
       "temporal_consistency", "1"},
  };
  for (const std::string database : {"loops", "no-such-database"}) {
    for (const Case& c : cases) {
      grpc::ClientContext context;
      v1::DetectLoopRequest request;
      request.set_database(database);
      const std::string descriptors = DescriptorBytes(10, 3);
      request.mutable_frame()->set_descriptors(descriptors);
      for (int i = 0; i < 10; ++i) request.mutable_frame()->add_keypoints();
      c.set(request.mutable_options());
      v1::DetectLoopResponse response;
      const grpc::Status status = stub->DetectLoop(&context, request, &response);
      EXPECT_EQ(status.error_code(), grpc::StatusCode::INVALID_ARGUMENT)
          << c.field << " on " << database << ": " << status.error_message();
      EXPECT_TRUE(Contains(status.error_message(), c.field)) << status.error_message();
      EXPECT_TRUE(Contains(status.error_message(), c.bound)) << status.error_message();
    }
  }
  EXPECT_TRUE(Answers(server->port()));
}

// 2. Transform's levelsup is bounded at the edge; the library takes any int.
TEST_F(HostileTest, TransformLevelsupIsBounded) {
  auto server = StartServer(ServerOptions{});
  auto stub = v1::VocabularyService::NewStub(ChannelTo(server->port()));
  const std::string descriptors = DescriptorBytes(100, 4);
  for (std::uint32_t levelsup : {0x80000000u, 0xFFFFFFFFu, 11u}) {
    grpc::ClientContext context;
    v1::TransformRequest request;
    request.set_descriptors(descriptors);
    request.set_with_features(true);
    request.set_levelsup(levelsup);
    v1::TransformResponse response;
    const grpc::Status status = stub->Transform(&context, request, &response);
    EXPECT_EQ(status.error_code(), grpc::StatusCode::INVALID_ARGUMENT) << levelsup;
    EXPECT_TRUE(Contains(status.error_message(), "levelsup")) << status.error_message();
    EXPECT_TRUE(Contains(status.error_message(), "0 to 10")) << status.error_message();
  }
  {
    grpc::ClientContext context;
    v1::TransformRequest request;
    request.set_descriptors(descriptors);
    request.set_with_features(true);
    request.set_levelsup(10);  // >= L: the root.
    v1::TransformResponse response;
    ASSERT_TRUE(stub->Transform(&context, request, &response).ok());
    EXPECT_EQ(response.features().nodes_size(), 1);
  }
  // The library: any int, no overflow; >= L is the root, negative the leaves.
  auto vocabulary = Vocabulary::FromSpec(testing::RandomTreeSpec(5, 2, 3), "random");
  const auto* data = reinterpret_cast<const std::uint8_t*>(descriptors.data());
  BowVector bow;
  FeatureVector root, huge, leaves, negative;
  vocabulary->Transform(data, 100, &bow, &root, 2);
  vocabulary->Transform(data, 100, &bow, &huge, INT_MAX);
  vocabulary->Transform(data, 100, &bow, &leaves, 0);
  vocabulary->Transform(data, 100, &bow, &negative, INT_MIN);
  EXPECT_EQ(huge, root);
  EXPECT_EQ(negative, leaves);
  EXPECT_TRUE(Answers(server->port()));
}

// 3. An expensive geometric check stops when the call's deadline passes and
// releases the detector: the next call on the database is answered at once.
TEST_F(HostileTest, ExpiredDetectLoopReleasesTheDetector) {
  auto server = StartServer(ServerOptions{});
  client::ClientOptions client_options;
  client_options.server = "127.0.0.1:" + std::to_string(server->port());
  client_options.max_attempts = 1;
  client::Client client(client_options);
  client.CreateDatabase("expensive");

  LoopDetectorOptions options;
  options.recent_exclusion = 0;
  options.temporal_consistency = 1;
  options.normalize_scores = false;
  options.min_normalized_score = 0;
  options.geometry.levelsup = 10;  // Every feature in the root: quadratic matching.
  options.geometry.check_orientation = false;
  options.geometry.ransac_max_iterations = kMaxRansacIterations;
  options.geometry.min_inliers = 1;

  constexpr std::size_t kFeatures = 12000;
  std::mt19937 random(7);
  std::uniform_real_distribution<float> coordinate(0, 1000);
  auto make_frame = [&](std::size_t n) {
    Frame frame;
    frame.descriptors = testing::RandomDescriptors(n, 11);
    frame.keypoints.resize(n);
    for (Keypoint& k : frame.keypoints) {
      k.x = coordinate(random);
      k.y = coordinate(random);
    }
    return frame;
  };
  const Frame stored = make_frame(kFeatures);
  client.DetectLoop("expensive", stored, true, options);  // Too early; stored.
  const Frame query = make_frame(kFeatures);              // Same descriptors, unrelated keypoints.

  // How long the check takes when nobody stops it.
  auto start = Clock::now();
  client.DetectLoop("expensive", query, false, options);
  const auto full = Clock::now() - start;

  // The same with a 200 ms deadline, then a small query on the same detector.
  auto stub = v1::PlaceDatabaseService::NewStub(ChannelTo(server->port()));
  grpc::ClientContext context;
  SetDeadline(&context, std::chrono::milliseconds(200));
  v1::DetectLoopRequest request;
  request.set_database("expensive");
  request.set_query_only(true);
  proto::ToProto(query, request.mutable_frame());
  proto::ToProto(options, request.mutable_options());
  v1::DetectLoopResponse response;
  start = Clock::now();
  const grpc::Status expired = stub->DetectLoop(&context, request, &response);
  EXPECT_EQ(expired.error_code(), grpc::StatusCode::DEADLINE_EXCEEDED);
  const Frame small = make_frame(50);
  client.DetectLoop("expensive", small, false, options);
  const auto next = Clock::now() - start;
  const auto ms = [](auto d) {
    return std::chrono::duration_cast<std::chrono::milliseconds>(d).count();
  };
  std::cout << "[hostile] full check " << ms(full) << " ms; expired call + next call " << ms(next)
            << " ms" << std::endl;
  EXPECT_GT(full, std::chrono::milliseconds(600)) << "the request is not expensive enough";
  EXPECT_LT(next, std::chrono::milliseconds(200) + full / 2);
  EXPECT_TRUE(Answers(server->port()));
}

// 4. Empty images cost memory too: they count against the caps.
TEST_F(HostileTest, ManyEmptyImagesCountAgainstTheCaps) {
  ServerOptions options;
  options.max_upload_bytes = 1u << 20;
  options.jobs.memory_limit_bytes = 1u << 20;
  auto server = StartServer(options);
  const std::vector<std::string> empty(200000);
  const grpc::Status status = Upload(server->port(), TrainOptionsProto(), empty, 20000);
  EXPECT_EQ(status.error_code(), grpc::StatusCode::RESOURCE_EXHAUSTED) << status.error_message();
  EXPECT_TRUE(Contains(status.error_message(), "per image")) << status.error_message();
  // Within the cap: accepted.
  std::vector<std::string> some(1000);
  some.push_back(DescriptorBytes(100, 5));
  std::string job;
  EXPECT_TRUE(Upload(server->port(), TrainOptionsProto(), some, 500, &job).ok());
  WaitForJob(server->port(), job);
  EXPECT_EQ(server->jobs().reserved_bytes(), 0u);
  EXPECT_TRUE(Answers(server->port()));
}

// 5. chunk_bytes is bounded; finished jobs keep only the newest results.
TEST_F(HostileTest, DownloadChunkBytesAndKeptResultsAreBounded) {
  ServerOptions options;
  options.jobs.max_kept_results = 2;
  const VocabularyPtr served = Vocabulary::FromSpec(testing::RandomTreeSpec(10, 4, 9), "random");
  auto server = StartServer(options, FakeTrainer(), served);
  auto stub = v1::TrainingService::NewStub(ChannelTo(server->port()));
  auto download = [&](const std::string& job, std::uint32_t chunk_bytes, std::size_t* chunks) {
    grpc::ClientContext context;
    v1::DownloadRequest request;
    request.set_job_id(job);
    request.set_chunk_bytes(chunk_bytes);
    auto reader = stub->DownloadVocabulary(&context, request);
    v1::VocabularyChunk chunk;
    std::size_t n = 0;
    while (reader->Read(&chunk)) ++n;
    if (chunks != nullptr) *chunks = n;
    return reader->Finish();
  };
  for (std::uint32_t bad : {1u, 4095u, (4u << 20) + 1}) {
    const grpc::Status status = download("", bad, nullptr);
    EXPECT_EQ(status.error_code(), grpc::StatusCode::INVALID_ARGUMENT) << bad;
    EXPECT_TRUE(Contains(status.error_message(), "chunk_bytes")) << status.error_message();
    EXPECT_TRUE(Contains(status.error_message(), "4096 to 4194304")) << status.error_message();
  }
  std::size_t chunks = 0;
  EXPECT_TRUE(download("", 4096, &chunks).ok());
  const std::size_t size = served->NativeImage().size();
  EXPECT_GT(chunks, 1u);
  EXPECT_EQ(chunks, (size + 4095) / 4096);
  EXPECT_TRUE(download("", 0, nullptr).ok());

  std::vector<std::string> jobs;
  for (int i = 0; i < 4; ++i) {
    std::string job;
    ASSERT_TRUE(
        Upload(server->port(), TrainOptionsProto(), {DescriptorBytes(50, 6)}, 1, &job).ok());
    EXPECT_EQ(WaitForJob(server->port(), job).state(), v1::JOB_STATE_SUCCEEDED);
    jobs.push_back(job);
  }
  // The two oldest results are dropped (their status stays), the newest two kept.
  for (int i = 0; i < 4; ++i) {
    const grpc::Status status = download(jobs[static_cast<std::size_t>(i)], 0, nullptr);
    if (i < 2) {
      EXPECT_EQ(status.error_code(), grpc::StatusCode::FAILED_PRECONDITION) << jobs[i];
      EXPECT_TRUE(Contains(status.error_message(), "dropped")) << status.error_message();
    } else {
      EXPECT_TRUE(status.ok()) << status.error_message();
    }
  }
  EXPECT_TRUE(Answers(server->port()));
}

// 6. A second server on the same port refuses to start.
TEST_F(HostileTest, SecondServerOnTheSamePortFails) {
  auto first = StartServer(ServerOptions{});
  ServerOptions options;
  options.listen = "127.0.0.1:" + std::to_string(first->port());
  try {
    auto second = StartServer(options);
    ADD_FAILURE() << "a second server started on port " << first->port();
  } catch (const Error& e) {
    EXPECT_EQ(e.code(), ErrorCode::kIo);
    EXPECT_TRUE(Contains(e.what(), "address in use")) << e.what();
  }
  EXPECT_TRUE(Answers(first->port()));
}

// 7. Bad TLS files are named; files of the data directory are private;
// echoed input is cut.
TEST_F(HostileTest, BadTlsFilesAreNamed) {
  testing::TempDir dir;
  const std::string garbage = (dir.path() / "garbage.pem").string();
  const std::string empty = (dir.path() / "empty.pem").string();
  std::ofstream(garbage) << "this is no certificate\n";
  std::ofstream(empty) << "";
  const std::string fake = (dir.path() / "fake.pem").string();
  std::ofstream(fake) << "-----BEGIN CERTIFICATE-----\nAAAA\n-----END CERTIFICATE-----\n";
  struct Case {
    std::string cert, key, flag, file;
  };
  std::vector<Case> cases = {
      {garbage, empty, "--tls-cert", garbage},
      {fake, empty, "--tls-cert", fake},
      {empty, garbage, "--tls-cert", empty},
      {(dir.path() / "missing.pem").string(), garbage, "--tls-cert", "missing.pem"}};
  const std::string d = dir.path().string();
  if (std::system(("cd '" + d +
                   "' && openssl req -x509 -newkey rsa:2048 -nodes -keyout key.pem -out cert.pem "
                   "-days 2 -subj /CN=localhost >/dev/null 2>&1 && openssl req -x509 -newkey "
                   "rsa:2048 -nodes -keyout other.key -out other.pem -days 2 -subj /CN=other "
                   ">/dev/null 2>&1")
                      .c_str()) == 0) {
    const std::string cert = d + "/cert.pem";
    const std::string fake_key = d + "/fake.key";
    std::ofstream(fake_key) << "-----BEGIN PRIVATE KEY-----\nAAAA\n-----END PRIVATE KEY-----\n";
    cases.push_back({cert, empty, "--tls-key", empty});
    cases.push_back({cert, garbage, "--tls-key", garbage});
    cases.push_back({cert, fake_key, "--tls-key", fake_key});
    cases.push_back({cert, d + "/other.key", "--tls-key", d + "/other.key"});  // Not cert's key.
  } else {
    std::cout << "[hostile] openssl command missing: key cases skipped" << std::endl;
  }
  for (const Case& c : cases) {
    ServerOptions options;
    options.tls_cert = c.cert;
    options.tls_key = c.key;
    try {
      auto server = StartServer(options);
      ADD_FAILURE() << "started with bad TLS files " << c.cert << " " << c.key;
    } catch (const Error& e) {
      std::cout << "[hostile] " << e.what() << std::endl;
      EXPECT_TRUE(Contains(e.what(), c.flag)) << e.what();
      EXPECT_TRUE(Contains(e.what(), c.file)) << e.what();
      EXPECT_FALSE(Contains(e.what(), "address in use")) << e.what();
    }
  }
  auto server = StartServer(ServerOptions{});
  EXPECT_TRUE(Answers(server->port()));
}

TEST_F(HostileTest, DataDirectoryFilesArePrivate) {
  testing::TempDir dir;
  const std::filesystem::path data = dir.path() / "data";
  ServerOptions options;
  options.data_dir = data.string();
  options.store.sync = SyncPolicy::kNone;
  {
    auto server = StartServer(options);
    client::ClientOptions client_options;
    client_options.server = "127.0.0.1:" + std::to_string(server->port());
    client::Client client(client_options);
    client.CreateDatabase("private");
    client.AddEntry("private", testing::RandomDescriptors(20, 8));
    server->Shutdown();
  }
  struct stat info {};
  ASSERT_EQ(::stat(data.c_str(), &info), 0);
  EXPECT_EQ(info.st_mode & 0777, 0700u);
  std::size_t files = 0;
  for (const auto& entry : std::filesystem::directory_iterator(data)) {
    ASSERT_EQ(::stat(entry.path().c_str(), &info), 0);
    EXPECT_EQ(info.st_mode & 077, 0u) << entry.path() << " mode " << std::oct << info.st_mode;
    ++files;
  }
  EXPECT_GE(files, 2u);
}

TEST_F(HostileTest, EchoedInputIsCut) {
  auto server = StartServer(ServerOptions{});
  auto stub = v1::PlaceDatabaseService::NewStub(ChannelTo(server->port()));
  const std::string name(100000, 'x');
  {
    grpc::ClientContext context;
    v1::CreateDatabaseRequest request;
    request.set_name(name);
    v1::DatabaseInfo info;
    const grpc::Status status = stub->CreateDatabase(&context, request, &info);
    EXPECT_EQ(status.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
    EXPECT_LT(status.error_message().size(), 512u);
    EXPECT_TRUE(Contains(status.error_message(), "(100000 bytes)")) << status.error_message();
  }
  {
    grpc::ClientContext context;
    v1::GetDatabaseRequest request;
    request.set_name(name);
    v1::DatabaseInfo info;
    const grpc::Status status = stub->GetDatabase(&context, request, &info);
    EXPECT_EQ(status.error_code(), grpc::StatusCode::NOT_FOUND);
    EXPECT_LT(status.error_message().size(), 512u);
  }
  {
    auto training = v1::TrainingService::NewStub(ChannelTo(server->port()));
    grpc::ClientContext context;
    v1::JobRequest request;
    request.set_job_id(name);
    v1::JobStatus job;
    const grpc::Status status = training->GetJob(&context, request, &job);
    EXPECT_EQ(status.error_code(), grpc::StatusCode::NOT_FOUND);
    EXPECT_LT(status.error_message().size(), 512u);
  }
  EXPECT_TRUE(Answers(server->port()));
}

// 8. With tokens, unauthenticated calls are refused while their metadata
// arrives: 8 unauthenticated 60 MiB transforms to a real server process are
// UNAUTHENTICATED and its memory does not grow by their size.
TEST_F(HostileTest, UnauthenticatedHugeRequestsAreRefusedBeforeTheBody) {
  testing::TempDir dir;
  auto vocabulary = Vocabulary::FromSpec(testing::RandomTreeSpec(5, 2, 3), "random");
  const std::string vocab = (dir.path() / "vocab.hbrb").string();
  SaveVocabulary(*vocabulary, vocab, VocabularyFormat::kNative);
  const std::string tokens = (dir.path() / "tokens").string();
  std::ofstream(tokens) << "secret-reader read\n";
  ::chmod(tokens.c_str(), 0600);
  testing::ServerChild child(vocab, (dir.path() / "data").string(),
                             {"--tokens", tokens, "--max-message-mb", "64"});
  ASSERT_TRUE(child.started()) << "hbrb_server did not start:\n" << child.process().RestOfOutput();
  ASSERT_TRUE(Answers(child.port(), "secret-reader"));
  const std::string pid = std::to_string(child.process().pid());
  const ProcFigures start = ReadProc(pid);
  Print("hbrb_server before", start);

  v1::TransformRequest request;  // One 60 MiB request, shared by the clients.
  request.mutable_descriptors()->assign((60u << 20) / 32 * 32, '\x5a');
  std::vector<std::thread> clients;
  std::atomic<int> unauthenticated{0};
  for (int i = 0; i < 8; ++i) {
    clients.emplace_back([&, i] {
      auto stub = v1::VocabularyService::NewStub(ChannelTo(child.port()));
      grpc::ClientContext context;
      SetDeadline(&context, std::chrono::milliseconds(30000));
      if (i % 2 == 1) context.AddMetadata("authorization", "Bearer wrong-token");
      v1::TransformResponse response;
      const grpc::Status status = stub->Transform(&context, request, &response);
      if (status.error_code() == grpc::StatusCode::UNAUTHENTICATED) ++unauthenticated;
    });
  }
  for (std::thread& t : clients) t.join();
  const ProcFigures end = ReadProc(pid);
  Print("hbrb_server after 8 unauthenticated 60 MiB transforms", end);
  EXPECT_EQ(unauthenticated.load(), 8);
  // Parsing one of them would take 60 MiB, all of them 480 MiB.
  EXPECT_LT(end.rss_kib - start.rss_kib, 60 * 1024);
  EXPECT_LE(end.threads, start.threads + 16);
  EXPECT_TRUE(Answers(child.port(), "secret-reader"));
  EXPECT_FALSE(Answers(child.port()));
  // The health service stays open to probes without a token.
  {
    grpc::ClientContext context;
    SetDeadline(&context, std::chrono::milliseconds(5000));
    auto health = grpc::health::v1::Health::NewStub(ChannelTo(child.port()));
    grpc::health::v1::HealthCheckRequest health_request;
    grpc::health::v1::HealthCheckResponse health_response;
    const grpc::Status health_status = health->Check(&context, health_request, &health_response);
    EXPECT_TRUE(health_status.ok()) << health_status.error_message();
  }
}

TEST_F(HostileTest, ATransportMemoryBelowTwoLargestMessagesIsRefused) {
  ServerOptions options;
  options.max_message_bytes = std::size_t{64} << 20;
  options.max_transport_memory_bytes = std::size_t{100} << 20;
  try {
    options.Check();
    ADD_FAILURE() << "a 100 MiB quota for 64 MiB messages was accepted";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("max_transport_memory_bytes"), std::string::npos)
        << e.what();
  }
  options.max_transport_memory_bytes = std::size_t{128} << 20;
  EXPECT_NO_THROW(options.Check());
}

// 9. 48 concurrent 30 MiB transforms offer a server 1.4 GiB at once. gRPC's
// memory quota (--max-transport-memory-mb) bounds what a real server process
// holds for them: calls beyond it are refused (RESOURCE_EXHAUSTED, or
// UNAVAILABLE for a connection gRPC closes to reclaim), none fails otherwise,
// every answer is right, and a largest request alone is still served. The
// clients are this process's, with the gRPC threads 48 concurrent calls take:
// not a HostileTest, whose checks of this process are for servers in it.
TEST(HostileClientsTest, ConcurrentHugeRequestsStayWithinTheTransportMemory) {
  const ProcFigures client_start = ReadProc();
  testing::TempDir dir;
  auto vocabulary = Vocabulary::FromSpec(testing::RandomTreeSpec(10, 4, 3), "random");
  const std::string vocab = (dir.path() / "vocab.hbrb").string();
  SaveVocabulary(*vocabulary, vocab, VocabularyFormat::kNative);
  // In a sanitized build, AddressSanitizer would keep up to 256 MiB the server
  // freed (its quarantine) resident: that is the sanitizer's, not the server's.
  const char* asan_options = std::getenv("ASAN_OPTIONS");
  const std::string sanitizer_options =
      std::string(asan_options ? asan_options : "") + ":quarantine_size_mb=16";
  ::setenv("ASAN_OPTIONS", sanitizer_options.c_str(), 1);
  testing::ServerChild child(vocab, (dir.path() / "data").string(),
                             {"--max-message-mb", "32", "--max-transport-memory-mb", "64"});
  if (asan_options) {
    ::setenv("ASAN_OPTIONS", asan_options, 1);
  } else {
    ::unsetenv("ASAN_OPTIONS");
  }
  ASSERT_TRUE(child.started()) << "hbrb_server did not start:\n" << child.process().RestOfOutput();
  ASSERT_TRUE(Answers(child.port()));
  const std::string pid = std::to_string(child.process().pid());
  const ProcFigures start = ReadProc(pid);
  Print("hbrb_server before", start);

  constexpr int kCalls = 48;
  constexpr std::size_t kDescriptors = (30u << 20) / 32;
  v1::TransformRequest request;  // Shared by the calls.
  request.mutable_descriptors()->assign(kDescriptors * 32, '\x5a');
  std::vector<std::unique_ptr<v1::VocabularyService::Stub>> stubs;
  for (int c = 0; c < 4; ++c) {  // Four clients' connections.
    stubs.push_back(v1::VocabularyService::NewStub(ChannelTo(child.port())));
  }
  grpc::CompletionQueue queue;
  std::vector<std::unique_ptr<grpc::ClientContext>> contexts;
  std::vector<std::unique_ptr<grpc::ClientAsyncResponseReader<v1::TransformResponse>>> calls;
  std::vector<v1::TransformResponse> responses(kCalls);
  std::vector<grpc::Status> statuses(kCalls);
  for (int i = 0; i < kCalls; ++i) {
    contexts.push_back(std::make_unique<grpc::ClientContext>());
    SetDeadline(contexts.back().get(), std::chrono::milliseconds(60000));
    calls.push_back(
        stubs[i % stubs.size()]->AsyncTransform(contexts.back().get(), request, &queue));
    calls.back()->Finish(&responses[i], &statuses[i], reinterpret_cast<void*>(std::intptr_t{i}));
  }
  int answered = 0, refused = 0;
  for (int done = 0; done < kCalls; ++done) {
    void* tag = nullptr;
    bool ok = false;
    ASSERT_TRUE(queue.Next(&tag, &ok));
    const auto i = static_cast<std::size_t>(reinterpret_cast<std::intptr_t>(tag));
    const grpc::Status& status = statuses[i];
    if (status.ok()) {
      ++answered;
      EXPECT_EQ(responses[i].num_descriptors(), kDescriptors);
    } else if (status.error_code() == grpc::StatusCode::RESOURCE_EXHAUSTED ||
               status.error_code() == grpc::StatusCode::UNAVAILABLE) {
      ++refused;
    } else {
      ADD_FAILURE() << "call " << i << ": " << status.error_code() << " " << status.error_message();
    }
  }
  responses.clear();
  const ProcFigures end = ReadProc(pid);
  Print("hbrb_server after 48 concurrent 30 MiB transforms (peak " +
            std::to_string(end.peak_rss_kib / 1024) + " MiB; " + std::to_string(answered) +
            " answered, " + std::to_string(refused) + " refused)",
        end);
  EXPECT_GT(refused, 0);
  // 48 x 30 MiB were offered at once. The quota is 64 MiB, and what a call
  // holds beyond gRPC's buffers (its parsed request, its answer) comes on top:
  // about 170 MiB here, against about 620 MiB without the quota.
  EXPECT_LT(end.peak_rss_kib - start.rss_kib, 400 * 1024);
  // A largest request alone fits the quota.
  {
    grpc::ClientContext context;
    SetDeadline(&context, std::chrono::milliseconds(30000));
    v1::TransformResponse response;
    const grpc::Status status = stubs[0]->Transform(&context, request, &response);
    EXPECT_TRUE(status.ok()) << status.error_code() << " " << status.error_message();
    EXPECT_EQ(response.num_descriptors(), kDescriptors);
  }
  EXPECT_TRUE(Answers(child.port()));
  // This process sent the 1.4 GiB: gRPC frees its buffers once the channels
  // are torn down, on its own threads, a little after the last reference goes.
  calls.clear();
  contexts.clear();
  stubs.clear();
  request.Clear();
  for (int i = 0; i < 200 && ReadProc().rss_kib > client_start.rss_kib + 256 * 1024; ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
  }
  const ProcFigures client_end = ReadProc();
  Print("this process after its channels closed", client_end);
  EXPECT_LE(client_end.rss_kib, client_start.rss_kib + 384 * 1024);
}

}  // namespace
}  // namespace hbrb
