// The service end to end: a real server on a loopback port and the C++
// client (or raw stubs where a test needs to misbehave), compared with the
// library's own results.
#include <arpa/inet.h>
#include <grpcpp/grpcpp.h>
#include <gtest/gtest.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

#include <atomic>
#include <cstdlib>
#include <fstream>
#include <opencv2/core.hpp>
#include <thread>

#include "hbrb/client/client.h"
#include "hbrb/client/connection.h"
#include "hbrb/core/scoring.h"
#include "hbrb/io/io.h"
#include "hbrb/place/place_store.h"
#include "hbrb/rpc/convert.h"
#include "hbrb/server/server.h"
#include "hbrb/server/trainer.h"
#include "hbrb/util/error.h"
#include "hbrb/v1/hbrb.grpc.pb.h"
#include "service_test_util.h"
#include "test_support.h"

namespace hbrb {
namespace {

using client::Client;
using client::ClientOptions;
using client::RpcError;
using server::Server;
using server::ServerOptions;

VocabularyPtr RandomVocabulary(std::uint32_t seed, int k = 8, int L = 3) {
  return Vocabulary::FromSpec(testing::RandomTreeSpec(k, L, seed), "random tree");
}

// A trainer that makes a random tree of the requested shape (fast, and a
// different checksum for every seed).
server::TrainerFunction RandomTrainer() {
  return [](TrainingSet data, const TrainingJobOptions& options,
            const server::JobProgress& progress, const server::JobCancelled&) {
    progress(0.5, "clustering");
    EXPECT_GT(data.size(), 0u);
    return RandomVocabulary(static_cast<std::uint32_t>(options.seed) + 1000, options.k, options.L);
  };
}

// A trainer that runs until it is cancelled.
server::TrainerFunction BlockingTrainer(std::atomic<int>* running) {
  return [running](TrainingSet, const TrainingJobOptions&, const server::JobProgress& progress,
                   const server::JobCancelled& cancelled) -> VocabularyPtr {
    ++*running;
    while (!cancelled()) {
      progress(0.1, "clustering");
      std::this_thread::sleep_for(std::chrono::milliseconds(5));
    }
    --*running;
    throw Error(ErrorCode::kCancelled, "cancelled");
  };
}

class TestServer {
 public:
  explicit TestServer(VocabularyPtr vocabulary, ServerOptions options = {},
                      server::TrainerFunction trainer = RandomTrainer()) {
    if (options.listen == ServerOptions{}.listen) options.listen = "127.0.0.1:0";
    server_ = std::make_unique<Server>(
        server::MakeServedVocabulary(std::move(vocabulary), VocabularyFormat::kNative, "test"),
        options, std::move(trainer));
    server_->Start();
  }
  std::string address() const { return "127.0.0.1:" + std::to_string(server_->port()); }
  Server& operator*() { return *server_; }
  Server* operator->() { return server_.get(); }

  ClientOptions Options() const {
    ClientOptions options;
    options.server = address();
    options.deadline = std::chrono::milliseconds(20000);
    return options;
  }

 private:
  std::unique_ptr<Server> server_;
};

std::vector<std::vector<std::uint8_t>> RandomImages(std::size_t count, std::size_t per_image,
                                                    std::uint32_t seed) {
  std::vector<std::vector<std::uint8_t>> images;
  for (std::size_t i = 0; i < count; ++i) {
    images.push_back(testing::RandomDescriptors(per_image, seed + static_cast<std::uint32_t>(i)));
  }
  return images;
}

TrainingJobOptions SmallTrainOptions(std::uint64_t seed = 1) {
  TrainingJobOptions options;
  options.k = 3;
  options.L = 2;
  options.seed = seed;
  return options;
}

// Waits (without a time limit: the test runner's timeout applies) for a
// condition that the server reaches asynchronously.
template <typename Condition>
void Eventually(Condition&& condition) {
  while (!condition()) std::this_thread::sleep_for(std::chrono::milliseconds(5));
}

// ---------------------------------------------------------------------------

class ServiceTest : public ::testing::Test {
 protected:
  void SetUp() override {
    vocabulary_ = RandomVocabulary(7);
    server_ = std::make_unique<TestServer>(vocabulary_);
    client_ = std::make_unique<Client>(server_->Options());
  }
  BowVector LibraryTransform(const std::vector<std::uint8_t>& descriptors) const {
    BowVector bow;
    vocabulary_->Transform(descriptors.data(), descriptors.size() / 32, &bow);
    return bow;
  }

  VocabularyPtr vocabulary_;
  std::unique_ptr<TestServer> server_;
  std::unique_ptr<Client> client_;
};

TEST_F(ServiceTest, InfoDescribesTheServedVocabulary) {
  const VocabularyInfo info = client_->Info();
  EXPECT_EQ(info.k, vocabulary_->k());
  EXPECT_EQ(info.L, vocabulary_->L());
  EXPECT_EQ(info.num_words, vocabulary_->num_words());
  EXPECT_EQ(info.num_nodes, vocabulary_->num_nodes());
  EXPECT_EQ(info.checksum, vocabulary_->checksum());
  EXPECT_EQ(info.scoring, ScoringType::kL1);
  EXPECT_EQ(info.weighting, WeightingType::kTfIdf);
  EXPECT_EQ(info.source, "test");
  EXPECT_EQ(info.server_version, HBRB_VERSION);
  EXPECT_EQ(info.dead_words, vocabulary_->Stats().dead_words);
  EXPECT_TRUE(client_->Healthy());
}

TEST_F(ServiceTest, TransformEqualsTheLibrary) {
  for (std::uint32_t seed = 1; seed <= 5; ++seed) {
    const std::vector<std::uint8_t> descriptors = testing::RandomDescriptors(300 * seed, seed);
    for (int levelsup : {0, 1, 2, 5}) {
      BowVector bow;
      FeatureVector features;
      vocabulary_->Transform(descriptors.data(), descriptors.size() / 32, &bow, &features,
                             levelsup);
      const client::TransformResult result = client_->Transform(descriptors, true, levelsup);
      EXPECT_EQ(result.bow, bow);
      EXPECT_EQ(result.features, features);
      EXPECT_EQ(result.vocabulary_checksum, vocabulary_->checksum());
    }
  }
  EXPECT_TRUE(client_->Transform(std::vector<std::uint8_t>{}).bow.empty());
}

TEST_F(ServiceTest, DescriptorsFromCvMat) {
  const std::vector<std::uint8_t> descriptors = testing::RandomDescriptors(64, 12);
  cv::Mat mat(64, 32, CV_8UC1);
  std::copy(descriptors.begin(), descriptors.end(), mat.data);
  EXPECT_EQ(client::DescriptorsFromMat(mat), descriptors);
  EXPECT_EQ(client_->Transform(mat).bow, LibraryTransform(descriptors));
  // A view of part of the rows is packed row by row.
  const cv::Mat rows = mat(cv::Range(0, 64), cv::Range::all()).rowRange(0, 32);
  EXPECT_EQ(client::DescriptorsFromMat(rows).size(), 32u * 32u);
  EXPECT_THROW(client::DescriptorsFromMat(cv::Mat(4, 16, CV_8UC1)), Error);
  EXPECT_THROW(client::DescriptorsFromMat(cv::Mat(4, 32, CV_32FC1)), Error);
}

TEST_F(ServiceTest, TransformBatchAndStreamEqualSingleTransforms) {
  const auto images = RandomImages(6, 200, 40);
  const auto batch = client_->TransformBatch(images);
  ASSERT_EQ(batch.size(), images.size());
  for (std::size_t i = 0; i < images.size(); ++i)
    EXPECT_EQ(batch[i].bow, LibraryTransform(images[i]));

  auto stub = v1::VocabularyService::NewStub(client_->channel());
  grpc::ClientContext context;
  auto stream = stub->TransformStream(&context);
  for (std::size_t i = 0; i < images.size(); ++i) {
    v1::TransformRequest request;
    request.set_descriptors(images[i].data(), images[i].size());
    request.set_frame_id(100 + i);
    ASSERT_TRUE(stream->Write(request));
    v1::TransformResponse response;
    ASSERT_TRUE(stream->Read(&response));
    EXPECT_EQ(response.frame_id(), 100 + i);
    EXPECT_EQ(response.num_descriptors(), 200u);
    EXPECT_EQ(proto::FromProto(response.bow(), "bow"), LibraryTransform(images[i]));
  }
  stream->WritesDone();
  EXPECT_TRUE(stream->Finish().ok());
}

// A TransformSession's transforms are the unary call's, all on one stream,
// which ends OK when the session closes.
TEST_F(ServiceTest, TransformSessionEqualsUnaryCallsOnOneStream) {
  client::TransformSession session(*client_);
  EXPECT_FALSE(session.open());
  for (std::uint32_t i = 0; i < 12; ++i) {
    const std::vector<std::uint8_t> descriptors = testing::RandomDescriptors(50 + 40 * i, 300 + i);
    const bool with_features = i % 2 == 1;
    const int levelsup = static_cast<int>(i % 3);
    const client::TransformResult streamed =
        session.Transform(descriptors, with_features, levelsup);
    const client::TransformResult unary = client_->Transform(descriptors, with_features, levelsup);
    EXPECT_EQ(streamed.bow, LibraryTransform(descriptors));
    EXPECT_EQ(streamed.bow, unary.bow);
    EXPECT_EQ(streamed.features, unary.features);
    EXPECT_EQ(streamed.features.empty(), !with_features);
    EXPECT_EQ(streamed.vocabulary_checksum, vocabulary_->checksum());
    EXPECT_TRUE(session.open());
  }
  session.Close();
  EXPECT_FALSE(session.open());
  Eventually([&] {
    return (*server_)->RenderMetrics().find(
               "hbrb_calls_total{method=\"TransformStream\",code=\"OK\"} 1\n") != std::string::npos;
  });
}

// A failure ends the session's stream with the unary call's error; the next
// transform opens a new one, with the expectation the client has then.
TEST_F(ServiceTest, TransformSessionReopensAfterAFailure) {
  client::TransformSession session(*client_);
  const std::vector<std::uint8_t> good = testing::RandomDescriptors(100, 5);
  EXPECT_EQ(session.Transform(good).bow, LibraryTransform(good));
  try {
    session.Transform(std::vector<std::uint8_t>(33, 1));  // Not whole descriptors.
    ADD_FAILURE() << "33 bytes were transformed";
  } catch (const RpcError& e) {
    EXPECT_EQ(e.status_code(), grpc::StatusCode::INVALID_ARGUMENT);
    EXPECT_EQ(std::string(e.what()).rfind("TransformStream: ", 0), 0u) << e.what();
  }
  EXPECT_FALSE(session.open());
  EXPECT_EQ(session.Transform(good).bow, LibraryTransform(good));
  // The open stream expected nothing; expecting another vocabulary now opens
  // a stream that the server refuses by its checksum ...
  client_->ExpectVocabulary(vocabulary_->checksum() ^ 1u);
  try {
    session.Transform(good);
    ADD_FAILURE() << "a foreign vocabulary's words were accepted";
  } catch (const client::VocabularyChangedError& e) {
    EXPECT_EQ(e.answered_checksum(), vocabulary_->checksum()) << e.what();
    EXPECT_EQ(e.pinned_checksum(), vocabulary_->checksum() ^ 1u) << e.what();
  }
  // ... and the served one works again.
  client_->ExpectVocabulary(vocabulary_->checksum());
  EXPECT_EQ(session.Transform(good).bow, LibraryTransform(good));
  EXPECT_TRUE(session.open());
}

// A server that never answers: the session's transform fails once the
// client's deadline has passed, not later and not never.
TEST(TransformSessionDeadline, AnUnansweredMessageFailsAtTheDeadline) {
  // A loopback socket that takes connections (the kernel's backlog) and never
  // speaks: the HTTP/2 handshake never ends.
  const int listener = socket(AF_INET, SOCK_STREAM, 0);
  ASSERT_GE(listener, 0);
  sockaddr_in address{};
  address.sin_family = AF_INET;
  address.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  socklen_t length = sizeof(address);
  ASSERT_EQ(bind(listener, reinterpret_cast<sockaddr*>(&address), length), 0);
  ASSERT_EQ(listen(listener, 8), 0);
  ASSERT_EQ(getsockname(listener, reinterpret_cast<sockaddr*>(&address), &length), 0);
  ClientOptions options;
  options.server = "127.0.0.1:" + std::to_string(ntohs(address.sin_port));
  options.deadline = std::chrono::milliseconds(400);
  options.wait_for_ready = true;
  Client client(options);
  {
    client::TransformSession session(client);
    for (int attempt = 0; attempt < 2; ++attempt) {
      const auto start = std::chrono::steady_clock::now();
      try {
        session.Transform(testing::RandomDescriptors(10, 1));
        ADD_FAILURE() << "a silent server answered";
      } catch (const RpcError& e) {
        EXPECT_EQ(e.status_code(), grpc::StatusCode::DEADLINE_EXCEEDED) << e.what();
        EXPECT_NE(std::string(e.what()).find("no answer within 400 ms"), std::string::npos)
            << e.what();
      }
      const auto took = std::chrono::steady_clock::now() - start;
      EXPECT_GE(took, std::chrono::milliseconds(400));
      EXPECT_LT(took, std::chrono::seconds(10));
      EXPECT_FALSE(session.open());
    }
  }  // Closing a session whose stream failed waits for nothing.
  close(listener);
}

// A server that goes away with the session's stream open: the next transform
// opens a new stream, whose tries fail with the channel's status, and fails
// soon after, not a crash or a wait for the deadline; so does the one after.
TEST(TransformSessionServerGone, AStreamTheServerEndedFailsAtOnce) {
  auto server = std::make_unique<TestServer>(RandomVocabulary(3));
  ClientOptions options = server->Options();
  options.deadline = std::chrono::milliseconds(5000);
  Client client(options);
  client::TransformSession session(client);
  const std::vector<std::uint8_t> descriptors = testing::RandomDescriptors(64, 2);
  EXPECT_FALSE(session.Transform(descriptors).bow.empty());
  server.reset();  // Shuts down at once, cancelling the open stream.
  std::this_thread::sleep_for(std::chrono::milliseconds(100));
  for (int attempt = 0; attempt < 2; ++attempt) {
    const auto start = std::chrono::steady_clock::now();
    try {
      session.Transform(descriptors);
      ADD_FAILURE() << "a stopped server answered";
    } catch (const RpcError& e) {
      EXPECT_NE(e.status_code(), grpc::StatusCode::OK);
      EXPECT_NE(e.status_code(), grpc::StatusCode::DEADLINE_EXCEEDED) << e.what();
    }
    EXPECT_LT(std::chrono::steady_clock::now() - start, std::chrono::milliseconds(4000));
    EXPECT_FALSE(session.open());
  }
}

// A server restarted on its port while a session's stream is open: the
// session's next transform opens a stream to it and is answered, as a
// unary call would be retried.
TEST(TransformSessionServerRestart, AStreamARestartEndedIsOpenedAgain) {
  const VocabularyPtr vocabulary = RandomVocabulary(3);
  auto server = std::make_unique<TestServer>(vocabulary);
  ClientOptions options = server->Options();
  options.deadline = std::chrono::milliseconds(10000);
  // A new stream waits for the channel to connect to the restarted server
  // (however gRPC's reconnect and retry waits fall).
  options.wait_for_ready = true;
  Client client(options);
  client::TransformSession session(client);
  const std::vector<std::uint8_t> descriptors = testing::RandomDescriptors(64, 2);
  BowVector expected;
  vocabulary->Transform(descriptors.data(), 64, &expected);
  EXPECT_EQ(session.Transform(descriptors).bow, expected);
  ServerOptions same_port;
  same_port.listen = server->address();
  server.reset();
  server = std::make_unique<TestServer>(vocabulary, same_port);
  ASSERT_EQ(server->address(), options.server);
  EXPECT_EQ(session.Transform(descriptors).bow, expected);
  EXPECT_TRUE(session.open());

  // With one try, the stream the restart ended fails the transform.
  client::ClientOptions once = options;
  once.max_attempts = 1;
  Client once_client(once);
  client::TransformSession once_session(once_client);
  EXPECT_EQ(once_session.Transform(descriptors).bow, expected);
  server.reset();
  server = std::make_unique<TestServer>(vocabulary, same_port);
  try {
    once_session.Transform(descriptors);
    ADD_FAILURE() << "a stream that the restart ended answered";
  } catch (const RpcError& e) {
    EXPECT_EQ(e.status_code(), grpc::StatusCode::UNAVAILABLE) << e.what();
  }
  EXPECT_FALSE(once_session.open());
}

TEST_F(ServiceTest, ScoreEqualsTheLibrary) {
  const auto a = testing::RandomDescriptors(400, 1);
  const auto b = testing::RandomDescriptors(400, 2);
  const BowVector va = LibraryTransform(a);
  const BowVector vb = LibraryTransform(b);
  EXPECT_EQ(client_->Score(va, vb), Score(va, vb, vocabulary_->scoring()));
  EXPECT_EQ(client_->ScoreDescriptors(a, b), Score(va, vb, vocabulary_->scoring()));
  EXPECT_DOUBLE_EQ(client_->ScoreDescriptors(a, a), 1.0);
  // Another scoring type re-normalises the vectors as that type requires.
  BowVector la = va;
  BowVector lb = vb;
  NormalizeForScoring(&la, ScoringType::kL2);
  NormalizeForScoring(&lb, ScoringType::kL2);
  EXPECT_EQ(client_->Score(va, vb, ScoringType::kL2), Score(la, lb, ScoringType::kL2));
}

TEST_F(ServiceTest, MalformedInputIsInvalidArgument) {
  std::vector<std::uint8_t> ragged = testing::RandomDescriptors(10, 3);
  ragged.pop_back();
  client_->CreateDatabase("m");
  EXPECT_EQ(CodeOf([&] { client_->Transform(ragged.data(), 0); }), grpc::StatusCode::OK);
  auto stub = v1::VocabularyService::NewStub(client_->channel());
  {
    grpc::ClientContext context;
    v1::TransformRequest request;
    request.set_descriptors(ragged.data(), ragged.size());
    v1::TransformResponse response;
    EXPECT_EQ(stub->Transform(&context, request, &response).error_code(),
              grpc::StatusCode::INVALID_ARGUMENT);
  }
  EXPECT_EQ(CodeOf([&] { client_->TransformBatch({ragged}); }), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_EQ(CodeOf([&] { client_->ScoreDescriptors(ragged, ragged); }),
            grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_EQ(CodeOf([&] { client_->AddEntry("m", ragged); }), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_EQ(CodeOf([&] { client_->Query("m", ragged); }), grpc::StatusCode::INVALID_ARGUMENT);
  const BowVector unsorted{{4, 0.5}, {1, 0.5}};
  EXPECT_EQ(CodeOf([&] { client_->AddEntry("m", unsorted); }), grpc::StatusCode::INVALID_ARGUMENT);
  const BowVector beyond{{static_cast<WordId>(vocabulary_->num_words()), 1.0}};
  EXPECT_EQ(CodeOf([&] { client_->Query("m", beyond); }), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_EQ(CodeOf([&] { client_->CreateDatabase("bad/name"); }),
            grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_EQ(client_->GetDatabase("m").entries, 0u);
}

TEST_F(ServiceTest, DatabaseLifecycleAndQueriesEqualTheLibrary) {
  const DatabaseInfo created = client_->CreateDatabase("map");
  EXPECT_EQ(created.vocabulary_checksum, vocabulary_->checksum());
  EXPECT_TRUE(created.usable);
  EXPECT_EQ(CodeOf([&] { client_->CreateDatabase("map"); }), grpc::StatusCode::ALREADY_EXISTS);
  client_->CreateDatabase("other");

  PlaceStore reference(vocabulary_->checksum(), vocabulary_->scoring());
  const auto images = RandomImages(30, 150, 70);
  for (std::size_t i = 0; i < images.size(); ++i) {
    const EntryMetadata metadata{static_cast<double>(i) * 0.1, "frame" + std::to_string(i)};
    const EntryId id = i % 2 == 0 ? client_->AddEntry("map", images[i], metadata)
                                  : client_->AddEntry("map", LibraryTransform(images[i]), metadata);
    EXPECT_EQ(id, reference.Add(LibraryTransform(images[i]), metadata));
  }
  client_->EraseEntry("map", 5);
  reference.Erase(5);
  EXPECT_EQ(CodeOf([&] { client_->EraseEntry("map", 5); }), grpc::StatusCode::NOT_FOUND);
  EXPECT_EQ(CodeOf([&] { client_->EraseEntry("map", 999); }), grpc::StatusCode::NOT_FOUND);
  EXPECT_EQ(client_->GetDatabase("map").entries, 29u);
  EXPECT_EQ(client_->GetDatabase("map").next_entry_id, 30u);

  for (std::size_t q = 0; q < 6; ++q) {
    DatabaseQueryOptions options;
    options.max_results = 4 + q;
    if (q % 2 == 1) options.max_id = 10 + q;
    options.min_score = q == 4 ? 0.02 : 0.0;
    const auto hits = client_->Query("map", images[q * 4], options, true);
    const auto expected = reference.Query(LibraryTransform(images[q * 4]), options);
    ASSERT_EQ(hits.size(), expected.size());
    for (std::size_t i = 0; i < hits.size(); ++i) {
      EXPECT_EQ(hits[i].entry, expected[i].entry);
      EXPECT_EQ(hits[i].score, expected[i].score);
      EXPECT_EQ(hits[i].metadata, expected[i].metadata.data);
      EXPECT_EQ(hits[i].timestamp, expected[i].metadata.timestamp);
      if (options.max_id) {
        EXPECT_LT(hits[i].entry, *options.max_id);
      }
    }
  }

  const auto listed = client_->ListDatabases();
  ASSERT_EQ(listed.size(), 2u);
  EXPECT_EQ(listed[0].name, "map");
  EXPECT_EQ(listed[1].name, "other");
  client_->DropDatabase("other");
  EXPECT_EQ(CodeOf([&] { client_->DropDatabase("other"); }), grpc::StatusCode::NOT_FOUND);
  EXPECT_EQ(CodeOf([&] { client_->GetDatabase("other"); }), grpc::StatusCode::NOT_FOUND);
  EXPECT_EQ(CodeOf([&] { client_->Query("other", images[0]); }), grpc::StatusCode::NOT_FOUND);
  EXPECT_EQ(CodeOf([&] { client_->AddEntry("other", images[0]); }), grpc::StatusCode::NOT_FOUND);
  EXPECT_EQ(client_->ListDatabases().size(), 1u);
}

TEST_F(ServiceTest, TrainingWatchDownloadActivate) {
  client_->CreateDatabase("before");
  const auto images = RandomImages(12, 100, 5);
  std::size_t progress_calls = 0;
  const std::string job = client_->UploadTraining(
      SmallTrainOptions(3), images, [&](std::size_t) { ++progress_calls; }, 5);
  EXPECT_FALSE(job.empty());
  EXPECT_EQ(progress_calls, 3u);
  std::vector<JobState> states;
  const TrainingJob done =
      client_->WatchJob(job, [&](const TrainingJob& s) { states.push_back(s.state); });
  EXPECT_EQ(done.state, JobState::kSucceeded);
  EXPECT_EQ(done.images, 12u);
  EXPECT_EQ(done.descriptors, 1200u);
  EXPECT_EQ(done.progress, 1.0);
  ASSERT_FALSE(states.empty());
  EXPECT_EQ(states.back(), JobState::kSucceeded);
  EXPECT_EQ(client_->GetJob(job).state, JobState::kSucceeded);
  EXPECT_EQ(client_->ListJobs().size(), 1u);
  EXPECT_EQ(CodeOf([&] { client_->GetJob("job-404"); }), grpc::StatusCode::NOT_FOUND);

  const VocabularyPtr trained = RandomVocabulary(3 + 1000, 3, 2);
  EXPECT_EQ(done.vocabulary_checksum, trained->checksum());
  for (VocabularyFormat format : {VocabularyFormat::kNative, VocabularyFormat::kOrbSlamText,
                                  VocabularyFormat::kOrbSlamBinary}) {
    const std::vector<std::uint8_t> file = client_->DownloadVocabulary(job, format);
    const LoadedVocabulary loaded = ParseVocabulary(file.data(), file.size(), "download");
    EXPECT_EQ(loaded.format, format);
    EXPECT_EQ(loaded.vocabulary->num_words(), trained->num_words());
    if (format == VocabularyFormat::kNative) {
      EXPECT_EQ(loaded.vocabulary->checksum(), trained->checksum());
      EXPECT_EQ(file, trained->NativeImage());
    }
  }
  // The smallest chunks (4 KiB) arrive in order and add up to the file
  // (hostile_test checks many chunks on a larger vocabulary).
  {
    auto stub = v1::TrainingService::NewStub(client_->channel());
    grpc::ClientContext context;
    v1::DownloadRequest request;
    request.set_job_id(job);
    request.set_chunk_bytes(4096);
    auto reader = stub->DownloadVocabulary(&context, request);
    v1::VocabularyChunk chunk;
    std::size_t chunks = 0;
    std::uint64_t offset = 0;
    while (reader->Read(&chunk)) {
      EXPECT_EQ(chunk.offset(), offset);
      EXPECT_LE(chunk.data().size(), 4096u);
      offset += chunk.data().size();
      ++chunks;
    }
    EXPECT_TRUE(reader->Finish().ok());
    EXPECT_EQ(offset, trained->NativeImage().size());
    EXPECT_EQ(chunks, (trained->NativeImage().size() + 4095) / 4096);
  }
  // The served vocabulary can be downloaded too.
  EXPECT_EQ(client_->DownloadVocabulary("", VocabularyFormat::kNative), vocabulary_->NativeImage());

  const VocabularyInfo now = client_->ActivateVocabulary(job);
  EXPECT_EQ(now.checksum, trained->checksum());
  EXPECT_EQ(client_->Info().checksum, trained->checksum());
  EXPECT_EQ(client_->Info().source, "job:" + job);
  EXPECT_TRUE(client_->GetJob(job).active);
  const auto probe = testing::RandomDescriptors(50, 9);
  BowVector expected;
  trained->Transform(probe.data(), 50, &expected);
  EXPECT_EQ(client_->Transform(probe).bow, expected);
  // The database of the old vocabulary is kept but unusable.
  EXPECT_FALSE(client_->GetDatabase("before").usable);
  EXPECT_EQ(CodeOf([&] { client_->Query("before", probe); }),
            grpc::StatusCode::FAILED_PRECONDITION);
  EXPECT_EQ(CodeOf([&] { client_->AddEntry("before", probe); }),
            grpc::StatusCode::FAILED_PRECONDITION);
  client_->CreateDatabase("after");
  EXPECT_EQ(client_->AddEntry("after", probe), 0u);
  client_->DropDatabase("before");
}

TEST_F(ServiceTest, TrainingInputErrors) {
  // No descriptors at all.
  EXPECT_EQ(CodeOf([&] { client_->UploadTraining(SmallTrainOptions(), {}); }),
            grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_EQ(
      CodeOf([&] { client_->UploadTraining(SmallTrainOptions(), {std::vector<std::uint8_t>{}}); }),
      grpc::StatusCode::INVALID_ARGUMENT);
  TrainingJobOptions k1 = SmallTrainOptions();
  k1.k = 1;
  EXPECT_EQ(CodeOf([&] { client_->UploadTraining(k1, RandomImages(2, 10, 1)); }),
            grpc::StatusCode::INVALID_ARGUMENT);
  TrainingJobOptions l0 = SmallTrainOptions();
  l0.L = 0;
  EXPECT_EQ(CodeOf([&] { client_->UploadTraining(l0, RandomImages(2, 10, 1)); }),
            grpc::StatusCode::INVALID_ARGUMENT);
  std::vector<std::uint8_t> ragged(33, 0);
  EXPECT_EQ(CodeOf([&] { client_->UploadTraining(SmallTrainOptions(), {ragged}); }),
            grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_EQ(CodeOf([&] { client_->ActivateVocabulary("job-77"); }), grpc::StatusCode::NOT_FOUND);
  EXPECT_EQ(CodeOf([&] { client_->DownloadVocabulary("job-77", VocabularyFormat::kNative); }),
            grpc::StatusCode::NOT_FOUND);
  EXPECT_TRUE(client_->ListJobs().empty());
  EXPECT_EQ((*server_)->jobs().reserved_bytes(), 0u);
}

TEST(ServiceLimits, OversizedMessagesAndUploadsAreResourceExhausted) {
  ServerOptions options;
  options.max_message_bytes = 1u << 20;
  options.max_upload_bytes = 64u << 10;
  TestServer server(RandomVocabulary(2), options);
  Client client(server.Options());
  const auto big = testing::RandomDescriptors((2u << 20) / 32, 1);
  EXPECT_EQ(CodeOf([&] { client.Transform(big); }), grpc::StatusCode::RESOURCE_EXHAUSTED);
  // 3 x 32 KiB in several messages: over the 64 KiB upload limit.
  EXPECT_EQ(
      CodeOf([&] { client.UploadTraining(SmallTrainOptions(), RandomImages(3, 1024, 1), {}, 1); }),
      grpc::StatusCode::RESOURCE_EXHAUSTED);
  EXPECT_TRUE(client.ListJobs().empty());
  Eventually([&] { return server->jobs().reserved_bytes() == 0; });
  // Within the limit it works.
  EXPECT_FALSE(client.UploadTraining(SmallTrainOptions(), RandomImages(1, 1024, 1)).empty());
}

TEST(ServiceLimits, TrainingMemoryCapAndQueueBound) {
  std::atomic<int> running{0};
  ServerOptions options;
  options.jobs.memory_limit_bytes = 100u << 10;
  options.jobs.max_queued_jobs = 1;
  TestServer server(RandomVocabulary(2), options, BlockingTrainer(&running));
  Client client(server.Options());
  const std::string first = client.UploadTraining(SmallTrainOptions(), RandomImages(1, 1024, 1));
  Eventually([&] { return running.load() == 1; });
  // The running job holds 32 KiB; 96 KiB more would pass the 100 KiB cap.
  EXPECT_EQ(CodeOf([&] { client.UploadTraining(SmallTrainOptions(), RandomImages(3, 1024, 2)); }),
            grpc::StatusCode::RESOURCE_EXHAUSTED);
  const std::string second = client.UploadTraining(SmallTrainOptions(), RandomImages(1, 512, 3));
  EXPECT_EQ(client.GetJob(second).state, JobState::kQueued);
  // One job may wait: a third is refused.
  EXPECT_EQ(CodeOf([&] { client.UploadTraining(SmallTrainOptions(), RandomImages(1, 16, 4)); }),
            grpc::StatusCode::RESOURCE_EXHAUSTED);
  EXPECT_EQ(client.CancelJob(second).state, JobState::kCancelled);
  client.CancelJob(first);
  EXPECT_EQ(client.WatchJob(first).state, JobState::kCancelled);
  EXPECT_EQ(running.load(), 0);
  EXPECT_EQ(server->jobs().reserved_bytes(), 0u);
  EXPECT_EQ(CodeOf([&] { client.ActivateVocabulary(first); }),
            grpc::StatusCode::FAILED_PRECONDITION);
}

TEST(ServiceDeadlines, AreHonoured) {
  std::atomic<int> running{0};
  TestServer server(RandomVocabulary(2), {}, BlockingTrainer(&running));
  Client client(server.Options());
  const std::string job = client.UploadTraining(SmallTrainOptions(), RandomImages(1, 64, 1));
  auto stub = v1::TrainingService::NewStub(client.channel());
  {
    // A watch of a job that does not end stops at the deadline.
    grpc::ClientContext context;
    context.set_deadline(std::chrono::system_clock::now() + std::chrono::milliseconds(300));
    v1::JobRequest request;
    request.set_job_id(job);
    auto reader = stub->WatchJob(&context, request);
    v1::JobStatus status;
    while (reader->Read(&status)) {
    }
    EXPECT_EQ(reader->Finish().error_code(), grpc::StatusCode::DEADLINE_EXCEEDED);
  }
  {
    auto vocabulary_stub = v1::VocabularyService::NewStub(client.channel());
    grpc::ClientContext context;
    context.set_deadline(std::chrono::system_clock::now() - std::chrono::seconds(1));
    v1::TransformBatchRequest request;
    request.add_images()->set_descriptors(std::string(3200, 'x'));
    v1::TransformBatchResponse response;
    EXPECT_EQ(vocabulary_stub->TransformBatch(&context, request, &response).error_code(),
              grpc::StatusCode::DEADLINE_EXCEEDED);
  }
  client.CancelJob(job);
  EXPECT_EQ(client.WatchJob(job).state, JobState::kCancelled);
}

TEST(ServiceUploads, CancelledAndDisconnectedUploadsLeaveNoJob) {
  TestServer server(RandomVocabulary(2));
  Client client(server.Options());
  const auto images = RandomImages(4, 256, 8);
  auto send_some = [&](v1::TrainingService::Stub* stub, grpc::ClientContext* context,
                       v1::UploadTrainingResponse* response) {
    auto writer = stub->UploadTraining(context, response);
    v1::UploadTrainingRequest message;
    proto::ToProto(SmallTrainOptions(), message.mutable_options());
    message.add_images(images[0].data(), images[0].size());
    EXPECT_TRUE(writer->Write(message));
    message.Clear();
    message.add_images(images[1].data(), images[1].size());
    EXPECT_TRUE(writer->Write(message));
    return writer;
  };
  {
    // Cancelled by the client mid-stream.
    auto stub = v1::TrainingService::NewStub(client.channel());
    grpc::ClientContext context;
    v1::UploadTrainingResponse response;
    auto writer = send_some(stub.get(), &context, &response);
    Eventually([&] { return server->jobs().reserved_bytes() > 0; });
    context.TryCancel();
    EXPECT_EQ(writer->Finish().error_code(), grpc::StatusCode::CANCELLED);
  }
  Eventually([&] { return server->jobs().reserved_bytes() == 0; });
  EXPECT_TRUE(client.ListJobs().empty());
  {
    // A client whose connection goes away mid-stream (its channel and call
    // are torn down without finishing).
    grpc::ChannelArguments arguments;
    arguments.SetInt(GRPC_ARG_USE_LOCAL_SUBCHANNEL_POOL, 1);
    auto channel =
        grpc::CreateCustomChannel(server.address(), grpc::InsecureChannelCredentials(), arguments);
    auto stub = v1::TrainingService::NewStub(channel);
    auto context = std::make_unique<grpc::ClientContext>();
    v1::UploadTrainingResponse response;
    auto writer = send_some(stub.get(), context.get(), &response);
    Eventually([&] { return server->jobs().reserved_bytes() > 0; });
    writer.reset();
    context.reset();
    stub.reset();
    channel.reset();
  }
  Eventually([&] { return server->jobs().reserved_bytes() == 0; });
  EXPECT_TRUE(client.ListJobs().empty());
  // The server is still fine.
  EXPECT_FALSE(client.UploadTraining(SmallTrainOptions(), images).empty());
}

TEST(ServiceTraining, RealTrainerEndToEnd) {
  TestServer server(RandomVocabulary(2), {}, server::LibraryTrainer(1));
  Client client(server.Options());
  const auto images = RandomImages(10, 80, 21);
  const TrainingJobOptions options = SmallTrainOptions(5);
  const std::string job = client.UploadTraining(options, images);
  const TrainingJob done = client.WatchJob(job);
  ASSERT_EQ(done.state, JobState::kSucceeded) << done.message;

  TrainingSet set;
  for (const auto& image : images) set.AddImage(image.data(), image.size() / 32);
  const TrainResult local = TrainVocabulary(std::move(set), server::ToTrainOptions(options, 1));
  EXPECT_EQ(done.vocabulary_checksum, local.vocabulary->checksum());
  const auto file = client.DownloadVocabulary(job, VocabularyFormat::kNative);
  EXPECT_EQ(file, local.vocabulary->NativeImage());
}

// ---------------------------------------------------------------------------

TEST(ServiceConcurrency, EightClientsGetTheLibrarysResults) {
  const VocabularyPtr vocabulary = RandomVocabulary(31, 10, 3);
  TestServer server(vocabulary);
  Client setup(server.Options());
  setup.CreateDatabase("shared");
  std::vector<std::thread> threads;
  std::atomic<int> mismatches{0};
  std::atomic<int> calls{0};
  for (int t = 0; t < 8; ++t) {
    threads.emplace_back([&, t] {
      Client client(server.Options());
      for (std::uint32_t i = 0; i < 15; ++i) {
        const auto descriptors = testing::RandomDescriptors(500, 1000 * t + i);
        BowVector expected;
        FeatureVector features;
        vocabulary->Transform(descriptors.data(), 500, &expected, &features, 1);
        const auto result = client.Transform(descriptors, true, 1);
        if (result.bow != expected || result.features != features) ++mismatches;
        client.AddEntry("shared", descriptors);
        const double score = client.ScoreDescriptors(descriptors, descriptors);
        if (score != Score(expected, expected, vocabulary->scoring())) ++mismatches;
        calls += 3;
      }
    });
  }
  for (auto& thread : threads) thread.join();
  EXPECT_EQ(mismatches.load(), 0);
  EXPECT_EQ(calls.load(), 8 * 15 * 3);
  EXPECT_EQ(setup.GetDatabase("shared").entries, 8u * 15u);
}

TEST(ServiceConcurrency, HotSwapUnderLoad) {
  const VocabularyPtr before = RandomVocabulary(41, 9, 3);
  TestServer server(before);
  Client control(server.Options());
  const std::string job = control.UploadTraining(SmallTrainOptions(8), RandomImages(3, 50, 1));
  ASSERT_EQ(control.WatchJob(job).state, JobState::kSucceeded);
  const VocabularyPtr after = RandomVocabulary(8 + 1000, 3, 2);

  std::atomic<bool> stop{false};
  std::atomic<bool> swapped{false};
  std::atomic<int> wrong{0};
  std::atomic<int> old_after_swap{0};
  std::atomic<int> seen_new{0};
  std::vector<std::thread> threads;
  for (int t = 0; t < 4; ++t) {
    threads.emplace_back([&, t] {
      Client client(server.Options());
      int after_swap_calls = 0;
      for (std::uint32_t i = 0; !stop || after_swap_calls < 3; ++i) {
        const auto descriptors = testing::RandomDescriptors(200, 77 * t + i);
        const bool swap_done_before_call = swapped.load();
        const auto result = client.Transform(descriptors);
        const VocabularyPtr& used =
            result.vocabulary_checksum == after->checksum() ? after : before;
        BowVector expected;
        used->Transform(descriptors.data(), 200, &expected);
        if (result.vocabulary_checksum != before->checksum() &&
            result.vocabulary_checksum != after->checksum()) {
          ++wrong;
        } else if (result.bow != expected) {
          ++wrong;
        }
        if (used == after) ++seen_new;
        if (swap_done_before_call && used == before) ++old_after_swap;
        if (swap_done_before_call) ++after_swap_calls;
      }
    });
  }
  std::this_thread::sleep_for(std::chrono::milliseconds(100));
  control.ActivateVocabulary(job);
  swapped = true;
  std::this_thread::sleep_for(std::chrono::milliseconds(100));
  stop = true;
  for (auto& thread : threads) thread.join();
  EXPECT_EQ(wrong.load(), 0);
  EXPECT_EQ(old_after_swap.load(), 0);
  EXPECT_GT(seen_new.load(), 0);
}

// A job reports its options as submitted: "not given" survives the round trip
// and is not replaced by the default it stands for.
TEST(TrainingJobConversion, OptionsAndStatusRoundTrip) {
  TrainingJobOptions options = SmallTrainOptions(9);
  options.scoring = ScoringType::kL2;
  options.label = "night";
  options.threads = 2;
  v1::TrainOptions message;
  proto::ToProto(options, &message);
  EXPECT_EQ(message.clusterer(), v1::CLUSTERER_UNSPECIFIED);
  EXPECT_EQ(message.weighting(), v1::WEIGHTING_UNSPECIFIED);
  EXPECT_EQ(message.scoring(), v1::SCORING_L2);
  const TrainingJobOptions back = proto::FromProto(message);
  EXPECT_EQ(back.k, 3);
  EXPECT_EQ(back.L, 2);
  EXPECT_EQ(back.seed, 9u);
  EXPECT_FALSE(back.clusterer.has_value());
  EXPECT_FALSE(back.weighting.has_value());
  EXPECT_EQ(back.scoring, ScoringType::kL2);
  EXPECT_EQ(back.label, "night");
  EXPECT_EQ(back.threads, 2);

  message.set_clusterer(static_cast<v1::Clusterer>(99));
  EXPECT_THROW(proto::FromProto(message), Error);

  TrainingJob job;
  job.id = "job-3";
  job.state = JobState::kSucceeded;
  job.progress = 1.0;
  job.options = options;
  job.vocabulary_checksum = 0x1234abcd;
  job.active = true;
  v1::JobStatus status;
  proto::ToProto(job, &status);
  EXPECT_EQ(status.state(), v1::JOB_STATE_SUCCEEDED);
  const TrainingJob job_back = proto::FromProto(status);
  EXPECT_EQ(job_back.id, "job-3");
  EXPECT_EQ(job_back.state, JobState::kSucceeded);
  EXPECT_EQ(job_back.vocabulary_checksum, 0x1234abcdu);
  EXPECT_TRUE(job_back.active);
  EXPECT_EQ(job_back.options.label, "night");
  status.set_state(v1::JOB_STATE_UNSPECIFIED);
  EXPECT_THROW(proto::FromProto(status), Error);
}

}  // namespace
}  // namespace hbrb
