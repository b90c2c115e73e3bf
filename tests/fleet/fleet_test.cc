// A fleet on loopback: hbrb_server processes behind nginx, configured by
// deploy/nginx/render_config.sh, driven by the client library. Vocabulary
// calls spread over every replica (counted by each server's metrics),
// database calls stay on the shard the consistent hash picks, a killed shard
// loses nothing and takes no other shard's databases with it, and a new
// shard takes over only its share of the databases.
#include "fleet.h"

#include <gtest/gtest.h>

#include <atomic>
#include <filesystem>
#include <map>
#include <memory>
#include <set>
#include <string>
#include <thread>
#include <vector>

#include "hbrb/client/client.h"
#include "hbrb/io/io.h"
#include "test_support.h"

namespace hbrb::testing {
namespace {

using client::Client;
using client::ClientOptions;
using client::RpcError;

// Servers that are both vocabulary replicas and shards, and nginx in front.
class FleetTest : public ::testing::Test {
 protected:
  void SetUp() override {
    if (FleetRouter::Binary().empty()) {
      GTEST_SKIP() << "nginx missing (scripts/install_deps.sh installs nginx-light)";
    }
    vocabulary_ = (dir_.path() / "vocabulary.hbrb").string();
    SaveVocabulary(*Vocabulary::FromSpec(RandomTreeSpec(10, 3, 5), "fleet"), vocabulary_,
                   VocabularyFormat::kNative);
    std::filesystem::create_directory(dir_.path() / "router");
    router_ = std::make_unique<FleetRouter>(dir_.path() / "router");
  }

  FleetServer& AddServer() {
    const std::filesystem::path data = dir_.path() / ("server" + std::to_string(servers_.size()));
    servers_.push_back(std::make_unique<FleetServer>(vocabulary_, data));
    servers_.back()->Start();
    return *servers_.back();
  }
  std::vector<std::string> Addresses(std::size_t count) const {
    std::vector<std::string> addresses;
    for (std::size_t i = 0; i < count; ++i) addresses.push_back(servers_[i]->address());
    return addresses;
  }
  // nginx over the first `count` servers, each a replica and a shard.
  void Route(std::size_t count) { router_->Start(Addresses(count), Addresses(count)); }

  ClientOptions ThroughRouter() const {
    ClientOptions options;
    options.server = router_->address();
    options.deadline = std::chrono::milliseconds(20000);
    options.retry_backoff = std::chrono::milliseconds(50);
    return options;
  }
  static ClientOptions Direct(const FleetServer& server) {
    ClientOptions options;
    options.server = server.address();
    options.deadline = std::chrono::milliseconds(20000);
    return options;
  }
  // The names of the databases each server holds, asked directly.
  std::vector<std::set<std::string>> Placement(std::size_t count) const {
    std::vector<std::set<std::string>> placement(count);
    for (std::size_t i = 0; i < count; ++i) {
      for (const DatabaseInfo& database : Client(Direct(*servers_[i])).ListDatabases()) {
        placement[i].insert(database.name);
      }
    }
    return placement;
  }
  static int ShardOf(const std::vector<std::set<std::string>>& placement, const std::string& name) {
    int shard = -1;
    for (std::size_t i = 0; i < placement.size(); ++i) {
      if (placement[i].count(name) != 0) {
        EXPECT_EQ(shard, -1) << name << " is on two shards";
        shard = static_cast<int>(i);
      }
    }
    return shard;
  }
  double Transforms(std::size_t server) const {
    return servers_[server]->Metric(R"(hbrb_calls_total{method="Transform",code="OK"})");
  }

  TempDir dir_;
  std::string vocabulary_;
  std::vector<std::unique_ptr<FleetServer>> servers_;
  std::unique_ptr<FleetRouter> router_;
};

TEST_F(FleetTest, TransformsSpreadOverEveryReplicaAndADatabaseStaysOnItsShard) {
  for (int i = 0; i < 3; ++i) AddServer();
  Route(3);
  const std::vector<std::uint8_t> descriptors = RandomDescriptors(200, 8);
  {
    Client client(ThroughRouter());
    const BowVector expected = client.Transform(descriptors).bow;
    for (int i = 1; i < 300; ++i) ASSERT_EQ(client.Transform(descriptors).bow, expected);
  }
  double total = 0;
  for (std::size_t i = 0; i < 3; ++i) {
    // nginx's round-robin: a third each (a call now and then goes to the
    // next replica while a connection is set up).
    EXPECT_GE(Transforms(i), 70) << "replica " << i;
    total += Transforms(i);
  }
  EXPECT_EQ(total, 300);

  // 60 databases through the router, two entries each.
  std::vector<std::string> names;
  {
    Client client(ThroughRouter());
    for (int i = 0; i < 60; ++i) {
      names.push_back("robot-" + std::to_string(i));
      client.CreateDatabase(names.back());
      client.AddEntry(names.back(), BowVector{{1, 0.5}, {2, 0.5}});
      client.AddEntry(names.back(), BowVector{{3, 1.0}});
    }
  }
  const auto placement = Placement(3);
  for (std::size_t i = 0; i < 3; ++i) {
    EXPECT_GE(placement[i].size(), 5u)
        << "shard " << i << " holds almost nothing; the router's log:\n"
        << router_->AccessLog();
  }
  // Every call for a database lands on its shard, from a new client too.
  for (int restart = 0; restart < 2; ++restart) {
    Client client(ThroughRouter());
    for (const std::string& name : names) {
      ASSERT_NE(ShardOf(placement, name), -1) << name;
      EXPECT_EQ(client.GetDatabase(name).entries, 2u) << name;
      // Only the second entry holds word 3.
      EXPECT_EQ(client.Query(name, BowVector{{3, 1.0}}).size(), 1u) << name;
    }
  }
  // The fleet-wide list asks each shard's own route.
  ClientOptions fleet = ThroughRouter();
  fleet.shards = router_->shard_addresses();
  std::vector<std::string> listed;
  for (const DatabaseInfo& database : Client(fleet).ListDatabases())
    listed.push_back(database.name);
  std::vector<std::string> sorted = names;
  std::sort(sorted.begin(), sorted.end());
  EXPECT_EQ(listed, sorted);
  // Through the one port it is refused, naming what to do.
  try {
    Client(ThroughRouter()).ListDatabases();
    ADD_FAILURE() << "ListDatabases through the router answered one shard's list";
  } catch (const RpcError& e) {
    EXPECT_EQ(e.status_code(), grpc::StatusCode::FAILED_PRECONDITION);
    EXPECT_NE(std::string(e.what()).find("every shard"), std::string::npos) << e.what();
  }
}

TEST_F(FleetTest, AKilledShardLosesNothingAndVocabularyCallsGoOn) {
  for (int i = 0; i < 3; ++i) AddServer();
  Route(3);
  std::map<std::string, std::uint64_t> acknowledged;
  {
    Client client(ThroughRouter());
    for (int i = 0; i < 30; ++i) {
      const std::string name = "map-" + std::to_string(i);
      client.CreateDatabase(name);
      for (int entry = 0; entry <= i % 4; ++entry) {
        client.AddEntry(name, BowVector{{static_cast<WordId>(entry + 1), 1.0}});
        ++acknowledged[name];
      }
    }
  }
  // Every acknowledged database is on exactly one shard. The victim is the
  // shard that holds the most (the hash of names and ports decides how many
  // each holds).
  const auto placement = Placement(3);
  std::size_t victim = 0;
  for (std::size_t i = 0; i < 3; ++i) {
    if (placement[i].size() > placement[victim].size()) victim = i;
  }
  for (const auto& [name, entries] : acknowledged) {
    ASSERT_NE(ShardOf(placement, name), -1) << name << " is on no shard; the router's log:\n"
                                            << router_->AccessLog();
  }

  // Vocabulary calls from two robots the whole time.
  std::atomic<bool> stop{false};
  std::atomic<int> done{0}, failed{0};
  std::vector<std::thread> robots;
  const std::vector<std::uint8_t> descriptors = RandomDescriptors(100, 9);
  for (int r = 0; r < 2; ++r) {
    robots.emplace_back([&] {
      Client client(ThroughRouter());
      while (!stop) {
        try {
          client.Transform(descriptors);
          ++done;
        } catch (const RpcError&) {
          ++failed;
        }
      }
    });
  }
  const auto wait_calls = [&](int more) {
    const int target = done + more;
    while (done < target) std::this_thread::sleep_for(std::chrono::milliseconds(5));
  };
  wait_calls(100);
  servers_[victim]->Kill();
  wait_calls(300);

  // The killed shard's databases are unavailable, never found elsewhere;
  // the others' answer as before.
  {
    Client client(ThroughRouter());
    for (const auto& [name, entries] : acknowledged) {
      if (ShardOf(placement, name) == static_cast<int>(victim)) {
        try {
          client.GetDatabase(name);
          ADD_FAILURE() << name << " answered while its shard is down";
        } catch (const RpcError& e) {
          EXPECT_EQ(e.status_code(), grpc::StatusCode::UNAVAILABLE) << name << ": " << e.what();
        }
        EXPECT_THROW(client.AddEntry(name, BowVector{{9, 1.0}}), RpcError);
        EXPECT_THROW(client.CreateDatabase(name), RpcError);
      } else {
        EXPECT_EQ(client.GetDatabase(name).entries, entries) << name;
      }
    }
  }
  servers_[victim]->Start();
  wait_calls(100);
  stop = true;
  for (std::thread& robot : robots) robot.join();
  // Calls in flight when the shard died were retried (Transform is
  // idempotent): none failed.
  EXPECT_EQ(failed, 0);

  // Back: every acknowledged entry is there, and no database moved.
  Client client(ThroughRouter());
  for (const auto& [name, entries] : acknowledged) {
    EXPECT_EQ(client.GetDatabase(name).entries, entries) << name;
  }
  EXPECT_EQ(Placement(3), placement);
}

TEST_F(FleetTest, AFourthShardTakesOverOnlyItsShareOfTheDatabases) {
  for (int i = 0; i < 3; ++i) AddServer();
  Route(3);
  std::vector<std::string> names;
  {
    Client client(ThroughRouter());
    for (int i = 0; i < 200; ++i) {
      names.push_back("fleet-robot-" + std::to_string(i));
      client.CreateDatabase(names.back());
      client.AddEntry(names.back(), BowVector{{static_cast<WordId>(i % 50 + 1), 1.0}});
    }
  }
  const auto before = Placement(3);

  // The fourth shard starts empty; the router is configured for four.
  FleetServer& fourth = AddServer();
  Route(4);
  std::vector<std::string> moved;
  {
    Client client(ThroughRouter());
    for (const std::string& name : names) {
      try {
        EXPECT_EQ(client.GetDatabase(name).entries, 1u);  // Still on its shard.
      } catch (const RpcError& e) {
        ASSERT_EQ(e.status_code(), grpc::StatusCode::NOT_FOUND) << e.what();
        moved.push_back(name);
      }
    }
  }
  // Consistent hashing: about a quarter move, and only to the new shard.
  EXPECT_GE(moved.size(), 25u);
  EXPECT_LE(moved.size(), 80u);

  // The move (README, "Adding a shard"): stop the shards, move each moved
  // database's files to the new shard's folder, start them again.
  for (std::size_t i = 0; i < 4; ++i) EXPECT_EQ(servers_[i]->Stop(), 0);
  for (const std::string& name : moved) {
    const int from = ShardOf(before, name);
    ASSERT_GE(from, 0) << name;
    for (const char* suffix : {".hbrbdb", ".wal", ".wal.next"}) {
      const auto source = servers_[from]->data_dir() / (name + suffix);
      if (std::filesystem::exists(source)) {
        std::filesystem::rename(source, fourth.data_dir() / (name + suffix));
      }
    }
  }
  for (std::size_t i = 0; i < 4; ++i) servers_[i]->Start();
  Client client(ThroughRouter());
  for (const std::string& name : names) EXPECT_EQ(client.GetDatabase(name).entries, 1u) << name;
  const auto after = Placement(4);
  EXPECT_EQ(after[3].size(), moved.size());
  for (std::size_t i = 0; i < 3; ++i) {
    for (const std::string& name : after[i]) EXPECT_EQ(before[i].count(name), 1u) << name;
  }
}

// The router's start-up check: a port that another process took while the
// router was down is not mistaken for the router's own.
TEST_F(FleetTest, TheRouterMovesOffAPortAnotherProcessTook) {
  AddServer();
  Route(1);
  const std::string first = router_->address();
  router_->Stop();
  const int taken = std::stoi(first.substr(first.rfind(':') + 1));
  const int listener = socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in address{};
  address.sin_family = AF_INET;
  address.sin_port = htons(static_cast<std::uint16_t>(taken));
  address.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  const int yes = 1;
  setsockopt(listener, SOL_SOCKET, SO_REUSEADDR, &yes, sizeof(yes));
  ASSERT_EQ(bind(listener, reinterpret_cast<sockaddr*>(&address), sizeof(address)), 0);
  ASSERT_EQ(listen(listener, 4), 0);
  Route(1);
  EXPECT_NE(router_->address(), first);
  EXPECT_EQ(Client(ThroughRouter()).Transform(RandomDescriptors(10, 3)).bow,
            Client(Direct(*servers_[0])).Transform(RandomDescriptors(10, 3)).bow);
  close(listener);
}

}  // namespace
}  // namespace hbrb::testing
