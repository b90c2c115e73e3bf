// The server's named place databases, durable under a data directory, and
// the loop detector of each.
#pragma once

#include <cstddef>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "hbrb/core/vocabulary.h"
#include "hbrb/loops/loop_detector.h"
#include "hbrb/place/place_store.h"

namespace hbrb::server {

struct DatabaseRegistryOptions {
  std::string data_dir;              // Durable databases here; empty = memory only.
  PlaceStoreOptions store;           // Every database's limits, sync policy and compaction.
  LogResourcesOptions logs;          // Sync threads and open log files shared by all databases.
  std::size_t max_databases = 1000;  // Databases at most, unavailable ones included.
  CompactionOptions compaction;      // How the shared compaction thread writes snapshots.
  // Throws Error (kInvalidArgument) naming the field out of range.
  void Check() const;
};

// What recovery found for one database.
struct DatabaseRecoveryOutcome {
  std::string name;        // Database name.
  bool recovered = false;  // False: unavailable, see `error`.
  StoreRecovery recovery;  // When recovered.
  std::string error;       // When not: the error, naming the file at fault.
};

// Thread-safe. With a data directory every database is a durable PlaceStore
// (<dir>/<name>.hbrbdb + <dir>/<name>.wal) and every add or erase is on disk
// before it is acknowledged; without one, databases live in memory only. All
// durable databases share one set of log threads, a cap on open log files
// and one compaction thread, however many there are.
class DatabaseRegistry {
 public:
  explicit DatabaseRegistry(DatabaseRegistryOptions options = {});
  ~DatabaseRegistry();
  DatabaseRegistry(const DatabaseRegistry&) = delete;
  DatabaseRegistry& operator=(const DatabaseRegistry&) = delete;

  // Throws Error: kInvalidArgument for a bad name, kAlreadyExists (also for
  // the name of an unavailable database), kResourceExhausted at
  // max_databases (naming the limit) or when the files cannot be written
  // for a full disk, kIo.
  std::shared_ptr<PlaceStore> Create(const std::string& name, std::uint32_t vocabulary_checksum,
                                     ScoringType scoring);
  // Removes a database, its loop detector and its files (an unavailable one
  // too). Throws Error (kNotFound, kIo).
  void Drop(const std::string& name);
  // Throws Error: kNotFound, or kDataLoss for a database that failed recovery
  // (the message names the file at fault).
  std::shared_ptr<PlaceStore> Get(const std::string& name) const;
  // Get for a call serving vocabulary `served`: a database of that vocabulary
  // whose files hold a word id beyond its word count (read while another
  // vocabulary was served, or recovered without one) is made unavailable
  // here, closed and its files left as they are, and is kDataLoss naming the
  // file, offset and word id, now and on every later call.
  std::shared_ptr<PlaceStore> Get(const std::string& name, const VocabularyWords& served);
  // Available databases, name-sorted.
  std::vector<std::pair<std::string, std::shared_ptr<PlaceStore>>> List() const;
  // Databases that failed recovery, name-sorted, with their errors.
  std::vector<std::pair<std::string, std::string>> Unavailable() const;

  // The loop detector of database `name` (whose store is `store`), kept in
  // the database's slot: made anew (a new sequence) when there is none, when
  // it works on another store object (the database was dropped and
  // recreated), on another vocabulary (a swap) or with other options. A
  // `read_only` caller never replaces the kept detector: when it does not
  // fit, it gets a detector of its own for this call. Throws Error
  // (kInvalidArgument) naming the field for invalid options, kNotFound when
  // the database is gone.
  std::shared_ptr<LoopDetector> Detector(const std::string& name,
                                         const std::shared_ptr<PlaceStore>& store,
                                         const VocabularyPtr& vocabulary,
                                         const LoopDetectorOptions& options, bool read_only);

  // Takes the data directory (creating it if needed, and locking it: one
  // process at a time) and recovers every database in it; one outcome per
  // snapshot found. The word ids of the databases of `served` (the vocabulary
  // served at start, when known) are checked against its word count. A
  // database that fails (out of memory included) is kept as unavailable: its
  // files are left untouched. Throws Error: kFailedPrecondition when another
  // process holds the directory, kIo when it cannot be created, locked or
  // read.
  std::vector<DatabaseRecoveryOutcome> Recover(
      const std::optional<VocabularyWords>& served = std::nullopt);
  // Compacts every durable database (snapshot + empty log), so that the next
  // start replays nothing. Returns the errors, one line per database.
  std::vector<std::string> CompactAll();
  // Closes every database and unlocks the data directory (for another
  // process); the registry is empty afterwards.
  void Release();

  const std::string& data_dir() const { return options_.data_dir; }
  const DatabaseRegistryOptions& options() const { return options_; }
  // The shared log threads, open files and compaction thread.
  const std::shared_ptr<StoreResources>& resources() const { return resources_; }

  // Throws Error (kInvalidArgument) unless name is 1-128 of [A-Za-z0-9_.-],
  // does not start with '.' and holds none of ".hbrbdb", ".wal", ".tmp."
  // (names whose files could be taken for another database's).
  static void ValidateName(const std::string& name);
  // True for exactly the file names of snapshots whose writing a crash
  // interrupted (removed at start).
  static bool IsInterruptedSnapshot(const std::string& filename);

 private:
  struct Slot {
    std::shared_ptr<PlaceStore> store;       // Null when unavailable.
    std::string error;                       // Why it is unavailable.
    std::shared_ptr<LoopDetector> detector;  // DetectLoop's, once used.
    VocabularyPtr detector_vocabulary;       // The vocabulary it was made with.
  };

  const DatabaseRegistryOptions options_;
  const std::shared_ptr<StoreResources> resources_;
  int lock_fd_ = -1;  // Holds an exclusive flock on <data_dir>/LOCK.
  mutable std::mutex mutex_;
  std::map<std::string, Slot> databases_;
};

}  // namespace hbrb::server
