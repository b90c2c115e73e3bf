// DetectLoop end to end: a real server on a loopback port, the C++ client and
// real frames of the RTAB-Map sequence, compared with an in-process
// hbrb::LoopDetector fed the same frames with the same options.
#include <grpcpp/grpcpp.h>
#include <gtest/gtest.h>

#include <algorithm>
#include <filesystem>
#include <string>
#include <thread>
#include <vector>

#include "hbrb/client/client.h"
#include "hbrb/eval/loop_eval.h"
#include "hbrb/io/io.h"
#include "hbrb/loops/loop_detector.h"
#include "hbrb/rpc/convert.h"
#include "hbrb/server/server.h"
#include "loops_test_util.h"
#include "service_test_util.h"
#include "test_support.h"

namespace hbrb {
namespace {

using client::Client;
using client::ClientOptions;
using client::RpcError;
using server::Server;
using server::ServerOptions;

// A server on a free loopback port.
class LoopbackServer {
 public:
  explicit LoopbackServer(VocabularyPtr vocabulary, ServerOptions options = {}) {
    options.listen = "127.0.0.1:0";
    server_ = std::make_unique<Server>(
        server::MakeServedVocabulary(std::move(vocabulary), VocabularyFormat::kNative, "test"),
        std::move(options), server::TrainerFunction());
    server_->Start();
  }
  ClientOptions Options(const std::string& token = "") const {
    ClientOptions options;
    options.server = "127.0.0.1:" + std::to_string(server_->port());
    options.deadline = std::chrono::milliseconds(20000);
    options.token = token;
    return options;
  }
  Server* operator->() { return server_.get(); }

 private:
  std::unique_ptr<Server> server_;
};

void ExpectSameResult(const LoopResult& actual, const LoopResult& expected,
                      const std::string& where) {
  SCOPED_TRACE(where);
  EXPECT_EQ(actual.status, expected.status);
  EXPECT_EQ(actual.query_id, expected.query_id);
  EXPECT_EQ(actual.added, expected.added);
  EXPECT_EQ(actual.top_entry, expected.top_entry);
  EXPECT_EQ(actual.top_score, expected.top_score);
  EXPECT_EQ(actual.prior_score, expected.prior_score);
  EXPECT_EQ(actual.match, expected.match);
  EXPECT_EQ(actual.score, expected.score);
  EXPECT_EQ(actual.normalized_score, expected.normalized_score);
  EXPECT_EQ(actual.island_first, expected.island_first);
  EXPECT_EQ(actual.island_last, expected.island_last);
  EXPECT_EQ(actual.island_score, expected.island_score);
  EXPECT_EQ(actual.consistent_queries, expected.consistent_queries);
  EXPECT_EQ(actual.matches, expected.matches);
  EXPECT_EQ(actual.inliers, expected.inliers);
  EXPECT_EQ(actual.fundamental, expected.fundamental);
  EXPECT_EQ(actual.match_timestamp, expected.match_timestamp);
}

bool AnyNonZero(const std::array<double, 9>& values) {
  return std::any_of(values.begin(), values.end(), [](double v) { return v != 0; });
}

// Every option away from its default (and still valid).
LoopDetectorOptions UnusualOptions() {
  LoopDetectorOptions options;
  options.recent_exclusion = 7;
  options.max_results = 11;
  options.min_score = 0.01;
  options.normalize_scores = false;
  options.min_prior_score = 0.02;
  options.min_normalized_score = 0.05;
  options.island_gap = 4;
  options.min_island_size = 2;
  options.temporal_consistency = 2;
  options.max_island_distance = 5;
  options.max_query_gap = 1;
  options.verify_geometry = false;
  options.geometry.levelsup = 3;
  options.geometry.max_hamming = 64;
  options.geometry.ratio = 0.8;
  options.geometry.check_orientation = false;
  options.geometry.orientation_bins = 12;
  options.geometry.min_inliers = 20;
  options.geometry.min_inlier_ratio = 0.5;
  options.geometry.ransac_threshold = 3;
  options.geometry.ransac_confidence = 0.95;
  options.geometry.ransac_max_iterations = 200;
  return options;
}

class LoopServiceTest : public ::testing::Test {
 protected:
  void SetUp() override {
    vocabulary_ = testing::InteropVocabulary();
    if (!vocabulary_ || testing::RtabmapFrames().empty()) {
      GTEST_SKIP() << "shared data missing: interop/dbow3-k10L5 or eval/rtabmap-loops under "
                   << testing::DataDir() << " (set HBRB_DATA_DIR)";
    }
    server_ = std::make_unique<LoopbackServer>(vocabulary_);
    client_ = std::make_unique<Client>(server_->Options());
  }

  // The sequence's frame i, stamped with 100 + i.
  static Frame StampedFrame(std::size_t i) {
    Frame frame = testing::RtabmapFrames()[i];
    frame.timestamp = 100.0 + static_cast<double>(i);
    return frame;
  }

  // Streams frames [begin, end) through the server and an oracle, expecting
  // equal answers; returns the server's.
  std::vector<LoopResult> Stream(const std::string& database, LoopDetector* oracle,
                                 std::size_t begin, std::size_t end,
                                 const LoopDetectorOptions& options) {
    std::vector<LoopResult> results;
    for (std::size_t i = begin; i < end; ++i) {
      const Frame frame = StampedFrame(i);
      results.push_back(client_->DetectLoop(database, frame, true, options));
      ExpectSameResult(results.back(), oracle->Detect(frame, true), "frame " + std::to_string(i));
    }
    return results;
  }

  VocabularyPtr vocabulary_;
  std::unique_ptr<LoopbackServer> server_;
  std::unique_ptr<Client> client_;
};

TEST_F(LoopServiceTest, AnswersAsTheLibraryDetectorOverTheWholeWalk) {
  HBRB_REQUIRE_DATA(truth_path, "eval/rtabmap-loops/ground_truth.bmp");
  const LoopGroundTruth truth = ReadLoopGroundTruth(truth_path.string());
  const std::size_t frames = testing::RtabmapFrames().size();
  client_->CreateDatabase("walk");
  LoopDetector oracle(vocabulary_);
  const std::vector<LoopResult> results = Stream("walk", &oracle, 0, frames, {});

  const LoopDetectorOptions defaults;
  std::size_t loops = 0;
  std::size_t true_loops = 0;
  std::optional<std::size_t> first_not_consistent;
  std::optional<std::size_t> first_loop;
  for (std::size_t i = 0; i < results.size(); ++i) {
    const LoopResult& result = results[i];
    EXPECT_EQ(result.query_id, i);
    EXPECT_TRUE(result.added);
    EXPECT_EQ(result.status == LoopStatus::kTooEarly, i <= defaults.recent_exclusion) << i;
    if (result.status == LoopStatus::kNotConsistent && !first_not_consistent) {
      first_not_consistent = i;
    }
    if (!result.detected()) continue;
    if (!first_loop) first_loop = i;
    ++loops;
    if (truth.IsLoop(i, result.match)) ++true_loops;
    EXPECT_GE(result.inliers, defaults.geometry.min_inliers) << i;
    EXPECT_GE(result.consistent_queries, defaults.temporal_consistency) << i;
    EXPECT_TRUE(AnyNonZero(result.fundamental)) << i;
    ASSERT_TRUE(result.match_timestamp.has_value()) << i;
    EXPECT_EQ(*result.match_timestamp, 100.0 + static_cast<double>(result.match));
  }
  ASSERT_TRUE(first_loop.has_value());
  // The revisit starts at frame 40: candidates come first, a loop only after
  // enough consistent queries.
  ASSERT_TRUE(first_not_consistent.has_value());
  EXPECT_LT(*first_not_consistent, *first_loop);
  EXPECT_GE(*first_loop, 40u);
  EXPECT_GE(static_cast<double>(true_loops), 0.9 * static_cast<double>(loops));
  EXPECT_EQ(client_->GetDatabase("walk").next_entry_id, frames);
}

TEST_F(LoopServiceTest, RepeatedFramesBecomeAVerifiedLoop) {
  // Frames 0-29, then 5, 6, 7, ... again: the repeats are more than
  // recent_exclusion (20) entries back.
  client_->CreateDatabase("repeat");
  LoopDetector oracle(vocabulary_);
  Stream("repeat", &oracle, 0, 30, {});
  std::size_t loops = 0;
  for (std::size_t repeat = 5; repeat < 12; ++repeat) {
    const Frame frame = StampedFrame(repeat);
    const LoopResult result = client_->DetectLoop("repeat", frame);
    ExpectSameResult(result, oracle.Detect(frame, true), "repeat of " + std::to_string(repeat));
    if (!result.detected()) continue;
    ++loops;
    EXPECT_EQ(result.match, repeat);
    EXPECT_GE(result.consistent_queries, 3);
    EXPECT_GE(result.inliers, 12u);
    EXPECT_GT(result.inliers, result.matches / 2);  // An image against itself.
    EXPECT_TRUE(AnyNonZero(result.fundamental));
  }
  EXPECT_GE(loops, 5u);
}

TEST_F(LoopServiceTest, FrameGeometryIsAsDurableAsItsEntry) {
  testing::TempDir dir;
  const std::string data_dir = (dir.path() / "data").string();
  const std::string crashed = (dir.path() / "crashed").string();
  ServerOptions options;
  options.data_dir = data_dir;
  LoopDetector oracle(vocabulary_);
  {
    LoopbackServer first(vocabulary_, options);
    Client client(first.Options());
    client.CreateDatabase("repeat");
    for (std::size_t i = 0; i < 30; ++i) {
      const Frame frame = StampedFrame(i);
      ExpectSameResult(client.DetectLoop("repeat", frame), oracle.Detect(frame, true),
                       "frame " + std::to_string(i));
    }
    // The files as a crash would leave them: everything in the log.
    std::filesystem::copy(data_dir, crashed, std::filesystem::copy_options::recursive);
  }
  // A restart starts a new sequence; the geometry of the frames added before
  // it is back, from the compacted snapshot and from the replayed log alike.
  for (const std::string& restart_dir : {data_dir, crashed}) {
    SCOPED_TRACE(restart_dir);
    options.data_dir = restart_dir;
    LoopbackServer restarted(vocabulary_, options);
    Client client(restarted.Options());
    const std::vector<std::uint8_t> state = oracle.database()->Serialize();
    LoopDetector fresh(vocabulary_, {},
                       PlaceStore::Deserialize(state.data(), state.size(), "oracle"));
    std::size_t loops = 0;
    for (std::size_t repeat = 5; repeat < 12; ++repeat) {
      const Frame frame = StampedFrame(repeat);
      const LoopResult result = client.DetectLoop("repeat", frame);
      ExpectSameResult(result, fresh.Detect(frame, true), "repeat of " + std::to_string(repeat));
      if (!result.detected()) continue;
      ++loops;
      EXPECT_EQ(result.match, repeat);
      EXPECT_GE(result.inliers, 12u);
      EXPECT_EQ(result.match_timestamp, 100.0 + static_cast<double>(repeat));
    }
    EXPECT_GE(loops, 4u);
  }
}

TEST_F(LoopServiceTest, QueryOnlyAddsNothing) {
  client_->CreateDatabase("walk");
  LoopDetector oracle(vocabulary_);
  Stream("walk", &oracle, 0, 25, {});
  const Frame frame = StampedFrame(3);
  const LoopResult result = client_->DetectLoop("walk", frame, /*add=*/false);
  ExpectSameResult(result, oracle.Detect(frame, false), "query only");
  EXPECT_FALSE(result.added);
  EXPECT_EQ(result.query_id, 25u);
  EXPECT_EQ(client_->GetDatabase("walk").next_entry_id, 25u);
  EXPECT_EQ(client_->GetDatabase("walk").entries, 25u);
  // The next added frame gets the id the query would have had.
  EXPECT_EQ(client_->DetectLoop("walk", StampedFrame(25)).query_id, 25u);
}

// Read-only calls between a writer's frames, with the writer's options and
// with others, change nothing the writer sees: its answers are those of a
// detector that never saw them, and the reader's are what that detector
// answers read-only.
TEST_F(LoopServiceTest, ReadOnlyCallsLeaveTheWritersSequenceAlone) {
  client_->CreateDatabase("walk");
  Client reader(server_->Options());
  LoopDetectorOptions other;
  other.temporal_consistency = 1;
  other.min_normalized_score = 0.1;
  LoopDetector oracle(vocabulary_);
  LoopDetector other_oracle(vocabulary_, other, oracle.database());
  const std::size_t frames = std::min<std::size_t>(testing::RtabmapFrames().size(), 70);
  std::size_t loops = 0;
  for (std::size_t i = 0; i < frames; ++i) {
    const Frame frame = StampedFrame(i);
    const LoopResult written = client_->DetectLoop("walk", frame);
    ExpectSameResult(written, oracle.Detect(frame, true), "writer frame " + std::to_string(i));
    if (written.detected()) ++loops;
    // The reader asks about a frame further along, both ways.
    const Frame ahead = StampedFrame((i * 7 + 3) % frames);
    ExpectSameResult(reader.DetectLoop("walk", ahead, /*add=*/false), oracle.Detect(ahead, false),
                     "reader, same options, after " + std::to_string(i));
    ExpectSameResult(reader.DetectLoop("walk", ahead, /*add=*/false, other),
                     other_oracle.Detect(ahead, false),
                     "reader, other options, after " + std::to_string(i));
  }
  EXPECT_GE(loops, 1u) << "the walk closed no loop: the sequence state was not exercised";
}

TEST_F(LoopServiceTest, QueryOnlyNeedsReadAndAddingNeedsWrite) {
  ServerOptions options;
  options.tokens = server::TokenTable::Parse("reader read\nwriter write\n", "tokens");
  LoopbackServer secured(vocabulary_, std::move(options));
  Client reader(secured.Options("reader"));
  Client writer(secured.Options("writer"));
  writer.CreateDatabase("walk");
  const Frame frame = StampedFrame(0);
  EXPECT_EQ(CodeOf([&] { reader.DetectLoop("walk", frame, /*add=*/true); }),
            grpc::StatusCode::PERMISSION_DENIED);
  EXPECT_EQ(CodeOf([&] { reader.DetectLoop("walk", frame, /*add=*/false); }), grpc::StatusCode::OK);
  EXPECT_EQ(reader.GetDatabase("walk").entries, 0u);
  EXPECT_TRUE(writer.DetectLoop("walk", frame, /*add=*/true).added);
  EXPECT_EQ(reader.GetDatabase("walk").entries, 1u);
}

TEST(LoopOptionsConversion, UnsetMeansDefaultAndEveryFieldRoundTrips) {
  EXPECT_TRUE((proto::FromProto(v1::LoopOptions()) == LoopDetectorOptions()));

  const LoopDetectorOptions unusual = UnusualOptions();
  EXPECT_FALSE((unusual == LoopDetectorOptions()));
  v1::LoopOptions message;
  proto::ToProto(unusual, &message);
  EXPECT_TRUE((proto::FromProto(message) == unusual));
  // Each field on its own: set in the message, it alone differs from the defaults.
  const google::protobuf::Descriptor* descriptor = v1::LoopOptions::descriptor();
  const google::protobuf::Reflection* reflection = message.GetReflection();
  for (int f = 0; f < descriptor->field_count(); ++f) {
    const google::protobuf::FieldDescriptor* field = descriptor->field(f);
    ASSERT_TRUE(reflection->HasField(message, field)) << field->name();
    if (field->name() == "geometry") continue;
    v1::LoopOptions single;
    single.GetReflection()
        ->MutableMessage(&single, field)
        ->CopyFrom(reflection->GetMessage(message, field));
    EXPECT_FALSE((proto::FromProto(single) == LoopDetectorOptions())) << field->name();
  }
  const google::protobuf::Descriptor* geometry = v1::GeometryOptions::descriptor();
  for (int f = 0; f < geometry->field_count(); ++f) {
    const google::protobuf::FieldDescriptor* field = geometry->field(f);
    ASSERT_TRUE(message.geometry().GetReflection()->HasField(message.geometry(), field))
        << field->name();
    v1::LoopOptions single;
    single.mutable_geometry()
        ->GetReflection()
        ->MutableMessage(single.mutable_geometry(), field)
        ->CopyFrom(message.geometry().GetReflection()->GetMessage(message.geometry(), field));
    EXPECT_FALSE((proto::FromProto(single) == LoopDetectorOptions()))
        << "geometry." << field->name();
  }

  // Zero and false set explicitly are kept.
  v1::LoopOptions zeros;
  zeros.mutable_recent_exclusion()->set_value(0);
  zeros.mutable_verify_geometry()->set_value(false);
  const LoopDetectorOptions parsed = proto::FromProto(zeros);
  EXPECT_EQ(parsed.recent_exclusion, 0u);
  EXPECT_FALSE(parsed.verify_geometry);
  EXPECT_EQ(parsed.max_results, LoopDetectorOptions().max_results);
}

TEST(LoopResultConversion, RoundTripsAndRejectsBadMessages) {
  LoopResult result;
  result.status = LoopStatus::kFailedGeometry;
  result.query_id = 41;
  result.added = true;
  result.top_entry = 3;
  result.top_score = 0.4;
  result.prior_score = 0.2;
  result.match = 4;
  result.score = 0.35;
  result.normalized_score = 1.75;
  result.island_first = 2;
  result.island_last = 5;
  result.island_score = 3.5;
  result.consistent_queries = 3;
  result.matches = 30;
  result.inliers = 9;
  result.fundamental = {1, 2, 3, 4, 5, 6, 7, 8, 9};
  result.match_timestamp = 12.5;
  v1::DetectLoopResponse message;
  proto::ToProto(result, &message);
  ExpectSameResult(proto::FromProto(message), result, "round trip");
  LoopResult bare;
  proto::ToProto(bare, &message);
  EXPECT_FALSE(message.has_top_entry_id());
  EXPECT_FALSE(message.has_match_timestamp());
  ExpectSameResult(proto::FromProto(message), bare, "bare round trip");

  std::string error;
  message.add_fundamental(1);
  EXPECT_EQ(testing::ErrorCodeOf([&] { proto::FromProto(message); }, &error),
            ErrorCode::kInvalidArgument);
  message.clear_fundamental();
  message.set_status(v1::LOOP_STATUS_UNSPECIFIED);
  EXPECT_EQ(testing::ErrorCodeOf([&] { proto::FromProto(message); }, &error),
            ErrorCode::kInvalidArgument);

  Frame frame;
  frame.descriptors.assign(64, 7);
  frame.keypoints.resize(2);
  frame.keypoints[1].x = 3;
  frame.keypoints[1].angle = 90;
  frame.keypoints[1].octave = 2;
  v1::Frame proto_frame;
  proto::ToProto(frame, &proto_frame);
  EXPECT_FALSE(proto_frame.has_timestamp());
  const Frame back = proto::FromProto(proto_frame, "frame");
  EXPECT_EQ(back.descriptors, frame.descriptors);
  ASSERT_EQ(back.keypoints.size(), 2u);
  EXPECT_EQ(back.keypoints[1].x, 3);
  EXPECT_EQ(back.keypoints[1].angle, 90);
  EXPECT_EQ(back.keypoints[1].octave, 2);
  EXPECT_FALSE(back.timestamp.has_value());
}

TEST_F(LoopServiceTest, OptionsChangeTheAnswers) {
  LoopDetectorOptions options;
  options.recent_exclusion = 5;
  options.temporal_consistency = 1;
  options.verify_geometry = false;
  client_->CreateDatabase("fast");
  LoopDetector oracle(vocabulary_, options);
  // Without geometry, frames need no keypoints.
  std::vector<LoopResult> results;
  for (std::size_t i = 0; i < 30; ++i) {
    Frame frame = StampedFrame(i);
    frame.keypoints.clear();
    results.push_back(client_->DetectLoop("fast", frame, true, options));
    ExpectSameResult(results.back(), oracle.Detect(frame, true), "frame " + std::to_string(i));
  }
  EXPECT_EQ(results[5].status, LoopStatus::kTooEarly);
  EXPECT_NE(results[6].status, LoopStatus::kTooEarly);  // The default exclusion is 20.
  std::size_t loops = 0;
  for (const LoopResult& result : results) {
    if (!result.detected()) continue;
    ++loops;
    EXPECT_GE(result.consistent_queries, 1);
    EXPECT_EQ(result.matches, 0u);  // No geometric check ran.
    EXPECT_FALSE(AnyNonZero(result.fundamental));
  }
  EXPECT_GT(loops, 0u);

  // Every option differs: still the library's answers.
  const LoopDetectorOptions unusual = UnusualOptions();
  client_->CreateDatabase("unusual");
  LoopDetector unusual_oracle(vocabulary_, unusual);
  Stream("unusual", &unusual_oracle, 0, 30, unusual);
}

TEST_F(LoopServiceTest, NewOptionsStartANewSequenceOnTheSameDatabase) {
  client_->CreateDatabase("walk");
  LoopDetector oracle(vocabulary_);
  Stream("walk", &oracle, 0, 25, {});
  LoopDetectorOptions changed;
  changed.temporal_consistency = 1;
  // The server's new detector works on the same database, knowing no earlier
  // frame: as a new library detector on the oracle's database.
  LoopDetector changed_oracle(vocabulary_, changed, oracle.database());
  const std::vector<LoopResult> results = Stream("walk", &changed_oracle, 25, 35, changed);
  EXPECT_EQ(results.front().prior_score, 0);
  EXPECT_GT(results[1].prior_score, 0);
  EXPECT_EQ(client_->GetDatabase("walk").next_entry_id, 35u);
}

TEST_F(LoopServiceTest, BadRequestsGiveClearStatusCodes) {
  client_->CreateDatabase("walk");
  for (std::size_t i = 0; i < 3; ++i) client_->DetectLoop("walk", StampedFrame(i));
  auto expect_error = [&](const Frame& frame, const LoopDetectorOptions& options,
                          grpc::StatusCode code, const std::string& mention,
                          const std::string& database = "walk") {
    try {
      client_->DetectLoop(database, frame, true, options);
      ADD_FAILURE() << "no error; expected one mentioning " << mention;
    } catch (const RpcError& e) {
      EXPECT_EQ(e.status_code(), code) << e.what();
      EXPECT_NE(std::string(e.what()).find(mention), std::string::npos) << e.what();
    }
  };
  Frame ragged = StampedFrame(3);
  ragged.descriptors.push_back(0);
  expect_error(ragged, {}, grpc::StatusCode::INVALID_ARGUMENT, "frame.descriptors");
  Frame short_keypoints = StampedFrame(3);
  short_keypoints.keypoints.pop_back();
  expect_error(short_keypoints, {}, grpc::StatusCode::INVALID_ARGUMENT, "frame.keypoints");
  Frame no_keypoints = StampedFrame(3);
  no_keypoints.keypoints.clear();
  expect_error(no_keypoints, {}, grpc::StatusCode::INVALID_ARGUMENT, "keypoints");
  expect_error(StampedFrame(3), {}, grpc::StatusCode::NOT_FOUND, "absent", "absent");
  LoopDetectorOptions bad_ratio;
  bad_ratio.geometry.ratio = 0;
  expect_error(StampedFrame(3), bad_ratio, grpc::StatusCode::INVALID_ARGUMENT, "geometry.ratio");
  LoopDetectorOptions bad_consistency;
  bad_consistency.temporal_consistency = 0;
  expect_error(StampedFrame(3), bad_consistency, grpc::StatusCode::INVALID_ARGUMENT,
               "temporal_consistency");
  // None of them touched the database or the sequence.
  EXPECT_EQ(client_->GetDatabase("walk").next_entry_id, 3u);
  const LoopResult next = client_->DetectLoop("walk", StampedFrame(3));
  EXPECT_EQ(next.query_id, 3u);
  EXPECT_GT(next.prior_score, 0);
  // An empty frame is a frame without features.
  EXPECT_EQ(client_->DetectLoop("walk", Frame{}).query_id, 4u);
}

TEST_F(LoopServiceTest, AKlScoredVocabularyCannotDetectLoops) {
  LoopbackServer kl(Vocabulary::FromSpec(
      testing::RandomTreeSpec(8, 3, 5, false, 1, 0.1, ScoringType::kKL), "kl tree"));
  Client client(kl.Options());
  client.CreateDatabase("walk");
  try {
    client.DetectLoop("walk", StampedFrame(0));
    ADD_FAILURE() << "a KL vocabulary detected loops";
  } catch (const RpcError& e) {
    EXPECT_EQ(e.status_code(), grpc::StatusCode::FAILED_PRECONDITION) << e.what();
    EXPECT_NE(std::string(e.what()).find("KL"), std::string::npos) << e.what();
  }
  EXPECT_EQ(client.GetDatabase("walk").entries, 0u);
}

TEST_F(LoopServiceTest, DropAndRecreateStartsANewDetector) {
  client_->CreateDatabase("walk");
  for (std::size_t i = 0; i < 25; ++i) client_->DetectLoop("walk", StampedFrame(i));
  client_->DropDatabase("walk");
  EXPECT_EQ(CodeOf([&] { client_->DetectLoop("walk", StampedFrame(25)); }),
            grpc::StatusCode::NOT_FOUND);
  client_->CreateDatabase("walk");
  LoopDetector oracle(vocabulary_);
  const std::vector<LoopResult> results = Stream("walk", &oracle, 25, 30, {});
  EXPECT_EQ(results.front().query_id, 0u);
  EXPECT_EQ(results.front().prior_score, 0);
  EXPECT_EQ(results.front().status, LoopStatus::kTooEarly);
}

TEST_F(LoopServiceTest, AVocabularySwapStartsANewDetector) {
  client_->CreateDatabase("walk");
  for (std::size_t i = 0; i < 5; ++i) client_->DetectLoop("walk", StampedFrame(i));
  const server::ServedVocabularyPtr original = (*server_)->vocabulary().Get();
  (*server_)->vocabulary().Swap(
      server::MakeServedVocabulary(Vocabulary::FromSpec(testing::RandomTreeSpec(8, 3, 9), "other"),
                                   VocabularyFormat::kNative, "other"));
  EXPECT_EQ(CodeOf([&] { client_->DetectLoop("walk", StampedFrame(5)); }),
            grpc::StatusCode::FAILED_PRECONDITION);
  // The same vocabulary served again: the sequence goes on.
  (*server_)->vocabulary().Swap(original);
  EXPECT_GT(client_->DetectLoop("walk", StampedFrame(5)).prior_score, 0);
  // An equal tree loaded again is another vocabulary object: a new sequence.
  HBRB_REQUIRE_DATA(path, "interop/dbow3-k10L5/vocabulary.yml.gz");
  VocabularyPtr reloaded = LoadVocabulary(path.string()).vocabulary;
  ASSERT_EQ(reloaded->checksum(), vocabulary_->checksum());
  (*server_)->vocabulary().Swap(
      server::MakeServedVocabulary(reloaded, VocabularyFormat::kYaml, path.string()));
  const LoopResult after = client_->DetectLoop("walk", StampedFrame(6));
  EXPECT_EQ(after.query_id, 6u);
  EXPECT_EQ(after.prior_score, 0);
}

TEST_F(LoopServiceTest, DatabasesDetectConcurrently) {
  // Expected answers first, from one oracle per database.
  const std::vector<std::pair<std::size_t, std::size_t>> ranges = {{0, 40}, {40, 84}};
  std::vector<std::vector<LoopResult>> expected(ranges.size());
  for (std::size_t d = 0; d < ranges.size(); ++d) {
    LoopDetector oracle(vocabulary_);
    for (std::size_t i = ranges[d].first; i < ranges[d].second; ++i) {
      expected[d].push_back(oracle.Detect(StampedFrame(i), true));
    }
    client_->CreateDatabase("db" + std::to_string(d));
  }
  std::vector<std::vector<LoopResult>> actual(ranges.size());
  std::vector<std::thread> threads;
  for (std::size_t d = 0; d < ranges.size(); ++d) {
    threads.emplace_back([&, d] {
      Client client(server_->Options());
      for (std::size_t i = ranges[d].first; i < ranges[d].second; ++i) {
        actual[d].push_back(client.DetectLoop("db" + std::to_string(d), StampedFrame(i)));
      }
    });
  }
  for (std::thread& thread : threads) thread.join();
  for (std::size_t d = 0; d < ranges.size(); ++d) {
    ASSERT_EQ(actual[d].size(), expected[d].size());
    for (std::size_t i = 0; i < actual[d].size(); ++i) {
      ExpectSameResult(actual[d][i], expected[d][i],
                       "database " + std::to_string(d) + " frame " + std::to_string(i));
    }
  }
}

}  // namespace
}  // namespace hbrb
