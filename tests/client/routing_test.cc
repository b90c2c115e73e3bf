// Where the client library sends calls and how it repeats them: address
// lists balanced round-robin, the retry policy of the channel's service config
// (idempotent calls only), the database name as routing metadata, the
// expected vocabulary a server refuses, and ListDatabases across shards.
#include <grpcpp/grpcpp.h>
#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <memory>
#include <mutex>
#include <set>
#include <string>
#include <thread>
#include <vector>

#include "client_test_server.h"
#include "hbrb/client/client.h"
#include "hbrb/client/connection.h"
#include "hbrb/rpc/metadata.h"
#include "hbrb/v1/hbrb.grpc.pb.h"
#include "hbrb/v1/keyframes.grpc.pb.h"
#include "test_support.h"

namespace hbrb::testing {
namespace {

using client::Client;
using client::ClientOptions;
using client::RpcError;

std::string Address(server::Server& server) { return "127.0.0.1:" + std::to_string(server.port()); }

// What a scripted server saw of the calls made to it.
struct Seen {
  std::mutex mutex;
  std::vector<std::string> methods;    // In order of arrival.
  std::vector<std::string> databases;  // x-hbrb-database of each call ("" = none).
  std::vector<std::string> expected;   // x-hbrb-vocabulary of each call ("" = none).
  std::atomic<int> failures_left{0};   // Calls still to answer UNAVAILABLE.

  grpc::Status Record(grpc::CallbackServerContext* context, const std::string& method) {
    const auto value = [&](const char* key) {
      const auto found = context->client_metadata().find(key);
      return found == context->client_metadata().end()
                 ? std::string()
                 : std::string(found->second.data(), found->second.size());
    };
    std::lock_guard lock(mutex);
    methods.push_back(method);
    databases.push_back(value("x-hbrb-database"));
    expected.push_back(value("x-hbrb-vocabulary"));
    if (failures_left.fetch_sub(1) > 0) {
      return grpc::Status(grpc::StatusCode::UNAVAILABLE, "scripted failure");
    }
    return grpc::Status::OK;
  }
  int Count(const std::string& method) {
    std::lock_guard lock(mutex);
    return static_cast<int>(std::count(methods.begin(), methods.end(), method));
  }
};

class ScriptedVocabularyService final : public v1::VocabularyService::CallbackService {
 public:
  explicit ScriptedVocabularyService(Seen* seen) : seen_(seen) {}
  grpc::ServerUnaryReactor* Transform(grpc::CallbackServerContext* context,
                                      const v1::TransformRequest*,
                                      v1::TransformResponse*) override {
    auto* reactor = context->DefaultReactor();
    reactor->Finish(seen_->Record(context, "Transform"));
    return reactor;
  }

 private:
  Seen* seen_;
};

class ScriptedDatabaseService final : public v1::PlaceDatabaseService::CallbackService {
 public:
  explicit ScriptedDatabaseService(Seen* seen) : seen_(seen) {}
  grpc::ServerUnaryReactor* AddEntry(grpc::CallbackServerContext* context,
                                     const v1::AddEntryRequest*, v1::AddEntryResponse*) override {
    auto* reactor = context->DefaultReactor();
    reactor->Finish(seen_->Record(context, "AddEntry"));
    return reactor;
  }
  grpc::ServerUnaryReactor* Query(grpc::CallbackServerContext* context, const v1::QueryRequest*,
                                  v1::QueryResponse*) override {
    auto* reactor = context->DefaultReactor();
    reactor->Finish(seen_->Record(context, "Query"));
    return reactor;
  }
  grpc::ServerUnaryReactor* GetDatabase(grpc::CallbackServerContext* context,
                                        const v1::GetDatabaseRequest*, v1::DatabaseInfo*) override {
    auto* reactor = context->DefaultReactor();
    reactor->Finish(seen_->Record(context, "GetDatabase"));
    return reactor;
  }
  grpc::ServerUnaryReactor* DetectLoop(grpc::CallbackServerContext* context,
                                       const v1::DetectLoopRequest*,
                                       v1::DetectLoopResponse* response) override {
    response->set_status(v1::LOOP_STATUS_TOO_EARLY);
    auto* reactor = context->DefaultReactor();
    reactor->Finish(seen_->Record(context, "DetectLoop"));
    return reactor;
  }

 private:
  Seen* seen_;
};

// A gRPC server on a loopback port whose answers the test scripts.
class ScriptedServer {
 public:
  // On `port`, or any free one (port() is 0 when `port` is taken).
  explicit ScriptedServer(int port = 0) : vocabulary_(&seen), databases_(&seen) {
    grpc::ServerBuilder builder;
    builder.AddListeningPort("127.0.0.1:" + std::to_string(port), grpc::InsecureServerCredentials(),
                             &port_);
    builder.RegisterService(&vocabulary_);
    builder.RegisterService(&databases_);
    server_ = builder.BuildAndStart();
  }
  ~ScriptedServer() { server_->Shutdown(); }
  std::string address() const { return "127.0.0.1:" + std::to_string(port_); }
  int port() const { return port_; }

  Seen seen;

 private:
  ScriptedVocabularyService vocabulary_;
  ScriptedDatabaseService databases_;
  int port_ = 0;
  std::unique_ptr<grpc::Server> server_;
};

ClientOptions ScriptedOptions(const ScriptedServer& server, int max_attempts) {
  ClientOptions options;
  options.server = server.address();
  options.max_attempts = max_attempts;
  options.retry_backoff = std::chrono::milliseconds(1);
  options.deadline = std::chrono::milliseconds(20000);
  return options;
}

TEST(ClientRouting, AddressListsAndTargetsAreCheckedBeforeAnyCall) {
  const auto refused = [](const std::string& server, const std::string& words) {
    ClientOptions options;
    options.server = server;
    try {
      options.Check();
      ADD_FAILURE() << server << " was accepted";
    } catch (const Error& e) {
      EXPECT_EQ(e.code(), ErrorCode::kInvalidArgument) << server;
      EXPECT_NE(std::string(e.what()).find(words), std::string::npos) << e.what();
    }
  };
  refused("", "empty");
  refused("replica-a:50051,replica-b:50051", "not an IP address");
  refused("127.0.0.1:1,[::1]:2", "mixes IPv4 and IPv6");
  refused("127.0.0.1:1,127.0.0.1", "not IP:PORT");
  refused("127.0.0.1:1,127.0.0.1:x", "port is not a number");
  for (const std::string accepted :
       {"127.0.0.1:1,127.0.0.1:2", "[::1]:1, [::1]:2", "dns:///localhost:50051",
        "ipv4:127.0.0.1:1,127.0.0.1:2", "localhost:50051"}) {
    ClientOptions options;
    options.server = accepted;
    EXPECT_NO_THROW(options.Check()) << accepted;
  }
  ClientOptions options;
  options.expected_vocabulary = "12345";
  EXPECT_THROW(options.Check(), Error);
  options.expected_vocabulary = "0123abcZ";
  EXPECT_THROW(options.Check(), Error);
  options.expected_vocabulary = "0123ABcd";
  EXPECT_NO_THROW(options.Check());
  options.max_attempts = 6;
  EXPECT_THROW(options.Check(), Error);
  options.max_attempts = 3;
  options.retry_backoff = std::chrono::milliseconds(3000);  // Longer than the reconnect bound.
  EXPECT_NO_THROW(options.Check());
  options.max_reconnect_backoff = std::chrono::milliseconds(0);
  EXPECT_THROW(options.Check(), Error);
  options.max_reconnect_backoff = std::chrono::seconds(121);
  EXPECT_THROW(options.Check(), Error);
  options.max_reconnect_backoff = std::chrono::seconds(120);
  EXPECT_NO_THROW(options.Check());
  options.retry_backoff = std::chrono::milliseconds(-1);
  EXPECT_THROW(options.Check(), Error);
  options.retry_backoff = std::chrono::milliseconds(60001);
  EXPECT_THROW(options.Check(), Error);
  options.retry_backoff = std::chrono::seconds(60);
  EXPECT_NO_THROW(options.Check());
}

TEST(ClientRouting, IdempotentCallsAreRetriedByTheChannelAndWritesNever) {
  ScriptedServer server;
  Client client(ScriptedOptions(server, 3));

  // Two scripted failures, then the third try answers: one call, three tries.
  server.seen.failures_left = 2;
  EXPECT_NO_THROW(client.Transform(RandomDescriptors(4, 1)));
  EXPECT_EQ(server.seen.Count("Transform"), 3);

  // Three failures exceed the three tries: the call fails UNAVAILABLE.
  server.seen.failures_left = 3;
  try {
    client.Query("map", BowVector{{1, 1.0}});
    ADD_FAILURE() << "Query succeeded";
  } catch (const RpcError& e) {
    EXPECT_EQ(e.status_code(), grpc::StatusCode::UNAVAILABLE);
  }
  EXPECT_EQ(server.seen.Count("Query"), 3);

  // An add is sent once: a repeat could add the entry twice.
  server.seen.failures_left = 1;
  EXPECT_THROW(client.AddEntry("map", BowVector{{1, 1.0}}), RpcError);
  EXPECT_EQ(server.seen.Count("AddEntry"), 1);

  // DetectLoop is repeated only when it adds nothing.
  server.seen.failures_left = 1;
  EXPECT_THROW(client.DetectLoop("map", Frame{}, /*add=*/true), RpcError);
  EXPECT_EQ(server.seen.Count("DetectLoop"), 1);
  server.seen.failures_left = 1;
  EXPECT_NO_THROW(client.DetectLoop("map", Frame{}, /*add=*/false));
  EXPECT_EQ(server.seen.Count("DetectLoop"), 3);

  // With max_attempts 1 nothing is repeated.
  Client once(ScriptedOptions(server, 1));
  server.seen.failures_left = 1;
  EXPECT_THROW(once.Transform(RandomDescriptors(4, 1)), RpcError);
  EXPECT_EQ(server.seen.Count("Transform"), 4);
}

// A server that could not be reached is tried again after retry_backoff,
// not after gRPC's own first reconnect wait (1 s, jittered by 20%, then 1.6
// times longer each time up to 120 s), which outlasts every retry.
TEST(ClientRouting, AServerThatIsBackIsReachedWithinTheReconnectBackoff) {
  int port = 0;
  {
    ScriptedServer first;
    port = first.port();
  }
  ClientOptions options;
  options.server = "127.0.0.1:" + std::to_string(port);
  options.max_attempts = 1;
  options.retry_backoff = std::chrono::milliseconds(20);
  options.max_reconnect_backoff = std::chrono::milliseconds(200);
  options.deadline = std::chrono::milliseconds(5000);
  Client client(options);
  const std::vector<std::uint8_t> descriptors = RandomDescriptors(4, 5);
  try {
    client.Transform(descriptors);
    ADD_FAILURE() << "a call succeeded with no server";
  } catch (const RpcError& e) {
    EXPECT_EQ(e.status_code(), grpc::StatusCode::UNAVAILABLE) << e.what();
  }
  const auto refused_at = std::chrono::steady_clock::now();

  ScriptedServer back(port);
  ASSERT_EQ(back.port(), port) << "another process took port " << port << " meanwhile";
  const auto back_at = std::chrono::steady_clock::now();
  bool reached = false;
  while (!reached && std::chrono::steady_clock::now() - back_at < std::chrono::seconds(4)) {
    try {
      client.Transform(descriptors);
      reached = true;
    } catch (const RpcError& e) {
      EXPECT_EQ(e.status_code(), grpc::StatusCode::UNAVAILABLE) << e.what();
      std::this_thread::sleep_for(std::chrono::milliseconds(5));
    }
  }
  const auto since = [](std::chrono::steady_clock::time_point start) {
    return std::chrono::duration_cast<std::chrono::milliseconds>(std::chrono::steady_clock::now() -
                                                                 start)
        .count();
  };
  ASSERT_TRUE(reached);
  // 20 ms of backoff (24 with its jitter) and a connection; with gRPC's own
  // backoff, 800 ms at least from the first try (the server's start-up
  // included).
  EXPECT_LT(since(back_at), 600) << "the client reached its server " << since(back_at)
                                 << " ms after it was back, " << since(refused_at)
                                 << " ms after its first try";
}

TEST(ClientRouting, DatabaseCallsCarryTheirDatabaseAndTheExpectedVocabulary) {
  ScriptedServer server;
  ClientOptions options = ScriptedOptions(server, 1);
  options.expected_vocabulary = "00c0ffee";
  Client client(options);
  client.Transform(RandomDescriptors(4, 2));
  client.AddEntry("robot-7", BowVector{{2, 1.0}});
  client.Query("robot-8", BowVector{{2, 1.0}});
  client.GetDatabase("robot-9");
  client.ExpectVocabulary(std::nullopt);
  client.Transform(RandomDescriptors(4, 2));
  std::lock_guard lock(server.seen.mutex);
  EXPECT_EQ(server.seen.methods, (std::vector<std::string>{"Transform", "AddEntry", "Query",
                                                           "GetDatabase", "Transform"}));
  EXPECT_EQ(server.seen.databases,
            (std::vector<std::string>{"", "robot-7", "robot-8", "robot-9", ""}));
  EXPECT_EQ(server.seen.expected,
            (std::vector<std::string>{"00c0ffee", "00c0ffee", "00c0ffee", "00c0ffee", ""}));
}

TEST(ClientRouting, AnAddressListBalancesCallsOverEveryServer) {
  const VocabularyPtr vocabulary = RandomTestVocabulary(7);
  ClientTestServer a(vocabulary), b(vocabulary), c(vocabulary);
  ClientOptions options = a.Options();
  options.server = Address(*a) + "," + Address(*b) + "," + Address(*c);
  Client client(options);
  const std::vector<std::uint8_t> descriptors = RandomDescriptors(50, 3);
  const TransformResult first = client.Transform(descriptors);
  for (int i = 0; i < 89; ++i) EXPECT_EQ(client.Transform(descriptors).bow, first.bow);
  // Round-robin: each of the three answered about a third of the 90 calls
  // (fewer for those whose connection came up after the first calls).
  std::uint64_t total = 0;
  for (server::Server* server : {&*a, &*b, &*c}) {
    EXPECT_GE(server->stats().requests.load(), 15u);
    total += server->stats().requests.load();
  }
  EXPECT_EQ(total, 90u);
}

TEST(ClientRouting, AServerOfAnotherVocabularyRefusesTheCall) {
  ClientTestServer served(RandomTestVocabulary(11));
  ClientTestServer other(RandomTestVocabulary(12));
  client::Connection connection = client::Connection::Open(served.Options());
  const std::uint32_t pinned = connection.pinned().checksum;

  // The pin travels with every call: the other server refuses before any work.
  ClientOptions options = other.Options();
  char hex[9];
  std::snprintf(hex, sizeof(hex), "%08x", pinned);
  options.expected_vocabulary = hex;
  Client client(options);
  const std::uint32_t other_checksum = (*other).vocabulary().Get()->vocabulary->checksum();
  try {
    client.Transform(RandomDescriptors(10, 4));
    ADD_FAILURE() << "Transform answered with another vocabulary";
  } catch (const client::VocabularyChangedError& e) {
    EXPECT_EQ(e.code(), ErrorCode::kFailedPrecondition);
    EXPECT_EQ(e.pinned_checksum(), pinned);
    EXPECT_EQ(e.answered_checksum(), other_checksum);
  }
  EXPECT_THROW(client.CreateDatabase("never-made"), client::VocabularyChangedError);
  EXPECT_TRUE((*other).databases().List().empty());
  // Info answers whatever the expectation: it is how a client learns it.
  EXPECT_NE(client.Info().checksum, pinned);

  // Connection::Open refuses a server serving another vocabulary.
  try {
    client::Connection::Open(options);
    ADD_FAILURE() << "Open accepted another vocabulary";
  } catch (const Error& e) {
    EXPECT_EQ(e.code(), ErrorCode::kFailedPrecondition);
  }

  // A malformed expectation is the client's error, named.
  auto stub = v1::VocabularyService::NewStub(
      grpc::CreateChannel(Address(*other), grpc::InsecureChannelCredentials()));
  grpc::ClientContext context;
  context.AddMetadata(proto::kExpectedVocabularyKey, "not-hex!");
  v1::TransformRequest request;
  v1::TransformResponse response;
  const grpc::Status status = stub->Transform(&context, request, &response);
  EXPECT_EQ(status.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_NE(status.error_message().find("x-hbrb-vocabulary"), std::string::npos);
}

TEST(ClientRouting, ARequestRoutedByAnotherDatabaseNameIsRefused) {
  ClientTestServer server(RandomTestVocabulary(31));
  const auto channel = grpc::CreateChannel(Address(*server), grpc::InsecureChannelCredentials());
  const auto routed_as = [](grpc::ClientContext* context, const std::string& name) {
    context->AddMetadata(proto::kDatabaseKey, name);
  };
  auto places = v1::PlaceDatabaseService::NewStub(channel);
  {
    grpc::ClientContext context;
    routed_as(&context, "robot-a");
    v1::CreateDatabaseRequest request;
    request.set_name("robot-b");
    v1::DatabaseInfo response;
    const grpc::Status status = places->CreateDatabase(&context, request, &response);
    EXPECT_EQ(status.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
    EXPECT_NE(status.error_message().find("robot-a"), std::string::npos) << status.error_message();
  }
  auto keyframes = v1::KeyFrameDatabaseService::NewStub(channel);
  {
    grpc::ClientContext context;
    routed_as(&context, "robot-a");
    v1::CreateKeyFrameDatabaseRequest request;
    request.set_name("robot-b");
    v1::KeyFrameDatabaseInfo response;
    EXPECT_EQ(keyframes->CreateKeyFrameDatabase(&context, request, &response).error_code(),
              grpc::StatusCode::INVALID_ARGUMENT);
  }
  EXPECT_TRUE((*server).databases().List().empty());
  // The client library's own calls agree with their metadata.
  Client client(server.Options());
  client.CreateDatabase("robot-b");
  EXPECT_EQ(client.GetDatabase("robot-b").entries, 0u);
}

TEST(ClientRouting, ListDatabasesAsksEveryShardAndFailsNamingOneThatIsDown) {
  const VocabularyPtr vocabulary = RandomTestVocabulary(21);
  ClientTestServer a(vocabulary);
  auto b = std::make_unique<ClientTestServer>(vocabulary);
  const std::string b_address = Address(**b);
  ClientOptions on_a = a.Options();
  ClientOptions on_b = a.Options();
  on_b.database_server = b_address;
  Client(on_a).CreateDatabase("zeta");
  Client(on_a).CreateDatabase("alpha");
  Client(on_b).CreateDatabase("mu");
  EXPECT_EQ((**b).databases().List().size(), 1u);

  ClientOptions fleet = a.Options();
  fleet.shards = {Address(*a), b_address};
  fleet.max_attempts = 1;
  Client client(fleet);
  std::vector<std::string> names;
  for (const DatabaseInfo& database : client.ListDatabases()) names.push_back(database.name);
  EXPECT_EQ(names, (std::vector<std::string>{"alpha", "mu", "zeta"}));

  b.reset();  // The shard stops.
  try {
    client.ListDatabases();
    ADD_FAILURE() << "a fleet-wide list without one shard was given";
  } catch (const RpcError& e) {
    EXPECT_EQ(e.status_code(), grpc::StatusCode::UNAVAILABLE);
    EXPECT_NE(std::string(e.what()).find(b_address), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace hbrb::testing
