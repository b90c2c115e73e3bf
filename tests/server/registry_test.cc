// The database registry's start-up: it removes only the temporary files the
// snapshot writer makes, refuses names that could collide with them, and one
// database that cannot be recovered never takes the others down.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>

#include "hbrb/place/database.h"
#include "hbrb/server/database_registry.h"
#include "hbrb/util/error.h"
#include "test_support.h"

namespace hbrb::server {
namespace {

namespace fs = std::filesystem;

TEST(DatabaseRegistry, InterruptedSnapshotPatternIsExact) {
  EXPECT_TRUE(DatabaseRegistry::IsInterruptedSnapshot("map.hbrbdb.tmp.1234.0"));
  EXPECT_TRUE(DatabaseRegistry::IsInterruptedSnapshot("a.b-c_d.hbrbdb.tmp.7.12"));
  EXPECT_FALSE(DatabaseRegistry::IsInterruptedSnapshot("keep.hbrbdb.tmp.1.hbrbdb"));
  EXPECT_FALSE(DatabaseRegistry::IsInterruptedSnapshot("keep.hbrbdb.tmp.1.wal"));
  EXPECT_FALSE(DatabaseRegistry::IsInterruptedSnapshot("map.hbrbdb.tmp.12"));
  EXPECT_FALSE(DatabaseRegistry::IsInterruptedSnapshot("map.hbrbdb.tmp.1.2.x"));
  EXPECT_FALSE(DatabaseRegistry::IsInterruptedSnapshot(".hbrbdb.tmp.1.2"));
  EXPECT_FALSE(DatabaseRegistry::IsInterruptedSnapshot("map.wal.dropped-at-40"));
}

TEST(DatabaseRegistry, NamesThatCouldCollideAreRefused) {
  for (const char* name : {"keep.hbrbdb.tmp.1", "x.hbrbdb", "y.wal", "z.tmp.3"}) {
    std::string message;
    EXPECT_EQ(testing::ErrorCodeOf([&] { DatabaseRegistry::ValidateName(name); }, &message),
              ErrorCode::kInvalidArgument)
        << name;
  }
  EXPECT_NO_THROW(DatabaseRegistry::ValidateName("keep.tmp1"));
  EXPECT_NO_THROW(DatabaseRegistry::ValidateName("robot-7.map_2"));
}

TEST(DatabaseRegistry, StartupRemovesOnlyTheWritersTemporaries) {
  testing::TempDir dir;
  const fs::path data = dir.path() / "data";
  {
    DatabaseRegistry registry(data.string(), DurabilityOptions{});
    registry.Recover();
    registry.Create("map", 7, ScoringType::kL1);
    registry.Release();
  }
  // A snapshot a crash interrupted, and a file an older server may have made
  // for a database whose name now is reserved: only the first goes.
  std::ofstream(data / "map.hbrbdb.tmp.99.0") << "half a snapshot";
  std::ofstream(data / "keep.hbrbdb.tmp.1.hbrbdb") << "not ours to delete";
  DatabaseRegistry registry(data.string(), DurabilityOptions{});
  const std::vector<DatabaseRecoveryOutcome> outcomes = registry.Recover();
  EXPECT_FALSE(fs::exists(data / "map.hbrbdb.tmp.99.0"));
  EXPECT_TRUE(fs::exists(data / "keep.hbrbdb.tmp.1.hbrbdb"));
  ASSERT_EQ(outcomes.size(), 2u);
  std::size_t recovered = 0;
  for (const DatabaseRecoveryOutcome& outcome : outcomes) recovered += outcome.recovered ? 1 : 0;
  EXPECT_EQ(recovered, 1u);
  EXPECT_NO_THROW(registry.Get("map"));
  // The other is listed as unavailable with an error, its file untouched.
  ASSERT_EQ(registry.Unavailable().size(), 1u);
  EXPECT_EQ(registry.Unavailable()[0].first, "keep.hbrbdb.tmp.1");
}

}  // namespace
}  // namespace hbrb::server
