// Durable databases through the service: what a client sees when the data
// directory is damaged, full or unwritable.
#include <grpcpp/grpcpp.h>
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>

#include "hbrb/client/client.h"
#include "hbrb/io/io.h"
#include "hbrb/server/server.h"
#include "hbrb/v1/hbrb.grpc.pb.h"
#include "service_test_util.h"
#include "test_support.h"

namespace hbrb {
namespace {

namespace fs = std::filesystem;
using client::Client;
using client::ClientOptions;
using client::RpcError;
using server::Server;
using server::ServerOptions;

class DurabilityServiceTest : public ::testing::Test {
 protected:
  void SetUp() override {
    vocabulary_ = Vocabulary::FromSpec(testing::RandomTreeSpec(8, 3, 11), "random tree");
    data_dir_ = (dir_.path() / "data").string();
  }

  std::unique_ptr<Server> StartServer(const std::string& data_dir) {
    ServerOptions options;
    options.listen = "127.0.0.1:0";
    options.data_dir = data_dir;
    auto server = std::make_unique<Server>(
        server::MakeServedVocabulary(vocabulary_, VocabularyFormat::kNative, "test"), options,
        server::TrainerFunction());
    server->Start();
    return server;
  }

  static ClientOptions Options(const Server& server) {
    ClientOptions options;
    options.server = "127.0.0.1:" + std::to_string(server.port());
    options.deadline = std::chrono::milliseconds(20000);
    return options;
  }

  BowVector Vector(std::uint32_t seed) const {
    std::vector<std::uint8_t> descriptors = testing::RandomDescriptors(50, seed);
    BowVector bow;
    vocabulary_->Transform(descriptors.data(), 50, &bow);
    return bow;
  }

  testing::TempDir dir_;
  VocabularyPtr vocabulary_;
  std::string data_dir_;
};

TEST_F(DurabilityServiceTest, ADamagedSnapshotMakesOnlyThatDatabaseUnavailable) {
  {
    auto server = StartServer(data_dir_);
    Client client(Options(*server));
    client.CreateDatabase("good");
    client.CreateDatabase("bad");
    for (std::uint32_t i = 0; i < 5; ++i) {
      client.AddEntry("good", Vector(i));
      client.AddEntry("bad", Vector(i));
    }
    server->Shutdown();
  }
  const std::string bad_snapshot = PlaceStore::SnapshotPath(data_dir_, "bad");
  std::vector<std::uint8_t> bytes = ReadFileBytes(bad_snapshot);
  bytes[bytes.size() / 2] ^= 0x40;
  WriteFileAtomically(bad_snapshot, bytes.data(), bytes.size());

  auto server = StartServer(data_dir_);
  Client client(Options(*server));
  EXPECT_EQ(client.GetDatabase("good").entries, 5u);
  try {
    client.Query("bad", Vector(1));
    FAIL() << "a damaged database answered";
  } catch (const RpcError& e) {
    EXPECT_EQ(e.status_code(), grpc::StatusCode::DATA_LOSS);
    EXPECT_NE(std::string(e.what()).find(bad_snapshot), std::string::npos) << e.what();
  }
  EXPECT_EQ(CodeOf([&] { client.AddEntry("bad", Vector(9)); }), grpc::StatusCode::DATA_LOSS);
  EXPECT_EQ(CodeOf([&] { client.CreateDatabase("bad"); }), grpc::StatusCode::ALREADY_EXISTS);
  // Listed apart, with the reason; its file is left as it was.
  std::vector<UnavailableDatabase> unavailable;
  const std::vector<DatabaseInfo> listed = client.ListDatabases(&unavailable);
  ASSERT_EQ(listed.size(), 1u);
  EXPECT_EQ(listed[0].name, "good");
  ASSERT_EQ(unavailable.size(), 1u);
  EXPECT_EQ(unavailable[0].name, "bad");
  EXPECT_NE(unavailable[0].error.find(bad_snapshot), std::string::npos);
  server->Shutdown();
  EXPECT_EQ(ReadFileBytes(bad_snapshot), bytes);

  // Dropping it (an administrator's decision) removes its files; the name is free again.
  auto again = StartServer(data_dir_);
  Client admin(Options(*again));
  admin.DropDatabase("bad");
  EXPECT_FALSE(fs::exists(bad_snapshot));
  admin.CreateDatabase("bad");
  EXPECT_EQ(admin.GetDatabase("bad").entries, 0u);
  again->Shutdown();
}

TEST_F(DurabilityServiceTest, OneServerAtATimeOwnsADataDirectory) {
  auto first = StartServer(data_dir_);
  try {
    StartServer(data_dir_);
    FAIL() << "two servers share one data directory";
  } catch (const Error& e) {
    EXPECT_EQ(e.code(), ErrorCode::kFailedPrecondition) << e.what();
    EXPECT_NE(std::string(e.what()).find("in use"), std::string::npos) << e.what();
  }
  first->Shutdown();
  first.reset();
  auto second = StartServer(data_dir_);  // Released with the first.
  second->Shutdown();
}

TEST_F(DurabilityServiceTest, ATornLogTailIsDroppedAndTheRestServed) {
  std::uintmax_t log_size = 0;
  {
    auto server = StartServer(data_dir_);
    Client client(Options(*server));
    client.CreateDatabase("map");
    for (std::uint32_t i = 0; i < 6; ++i) client.AddEntry("map", Vector(i));
    // A crash: no compaction at shutdown. Copy the files as they are now.
    log_size = fs::file_size(PlaceStore::LogPath(data_dir_, "map"));
    fs::copy(data_dir_, data_dir_ + ".crashed", fs::copy_options::recursive);
    server->Shutdown();
  }
  const std::string crashed = data_dir_ + ".crashed";
  fs::resize_file(PlaceStore::LogPath(crashed, "map"), log_size - 5);
  auto server = StartServer(crashed);
  Client client(Options(*server));
  // The last add was torn: the five before it are there.
  EXPECT_EQ(client.GetDatabase("map").entries, 5u);
  EXPECT_EQ(client.AddEntry("map", Vector(100)), 5u);
  const auto hits = client.Query("map", Vector(3));
  ASSERT_FALSE(hits.empty());
  EXPECT_EQ(hits[0].entry, 3u);
}

TEST_F(DurabilityServiceTest, AFullDiskIsAnErrorAndNothingIsAcknowledged) {
  auto server = StartServer(data_dir_);
  Client client(Options(*server));
  client.CreateDatabase("map");
  client.AddEntry("map", Vector(1));
  server->Shutdown();
  server.reset();
  // Every write to the log now fails as on a full disk.
  const std::string log = PlaceStore::LogPath(data_dir_, "map");
  fs::remove(log);
  fs::create_symlink("/dev/full", log);
  server = StartServer(data_dir_);
  Client again(Options(*server));
  try {
    again.AddEntry("map", Vector(2));
    FAIL() << "an add was acknowledged on a full disk";
  } catch (const RpcError& e) {
    EXPECT_EQ(e.status_code(), grpc::StatusCode::RESOURCE_EXHAUSTED);
    EXPECT_NE(std::string(e.what()).find("No space left"), std::string::npos) << e.what();
  }
  EXPECT_EQ(again.GetDatabase("map").entries, 1u);
  EXPECT_EQ(again.GetDatabase("map").next_entry_id, 1u);
  server->Shutdown();
}

TEST_F(DurabilityServiceTest, AnUnwritableDataDirectoryIsAClearError) {
  // A file where the directory should be: refused even to root.
  const std::string file = (dir_.path() / "occupied").string();
  std::ofstream(file) << "x";
  ServerOptions options;
  options.listen = "127.0.0.1:0";
  options.data_dir = file + "/data";
  Server server(server::MakeServedVocabulary(vocabulary_, VocabularyFormat::kNative, "test"),
                options, server::TrainerFunction());
  try {
    server.Start();
    FAIL() << "started on an unusable data directory";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find(file), std::string::npos) << e.what();
  }

  // The directory goes away under a running server: creating a database fails
  // with a message naming it, and nothing is half made.
  auto running = StartServer(data_dir_);
  Client client(Options(*running));
  fs::remove_all(data_dir_);
  std::ofstream(data_dir_) << "not a directory any more";
  try {
    client.CreateDatabase("map");
    FAIL() << "created a database with nowhere to keep it";
  } catch (const RpcError& e) {
    EXPECT_NE(std::string(e.what()).find(data_dir_), std::string::npos) << e.what();
  }
  EXPECT_EQ(CodeOf([&] { client.GetDatabase("map"); }), grpc::StatusCode::NOT_FOUND);
  running->Shutdown();
}

}  // namespace
}  // namespace hbrb
