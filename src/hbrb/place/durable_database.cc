#include "hbrb/place/durable_database.h"

#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <filesystem>
#include <string_view>
#include <vector>

#include "hbrb/io/io.h"
#include "hbrb/util/bytes.h"
#include "hbrb/util/error.h"

namespace hbrb {
namespace {

// Log record payloads, little-endian. Add: u8 1, u64 id, f64 timestamp,
// u32 + metadata bytes, u32 + geometry bytes, u32 word count, (u32 word,
// f64 value) per word. Erase: u8 2, u64 id.
constexpr std::uint8_t kAddRecord = 1;
constexpr std::uint8_t kEraseRecord = 2;

RecordLogOptions LogOptions(const DurabilityOptions& options) {
  RecordLogOptions log_options;
  log_options.sync = options.sync;
  log_options.max_record_bytes = options.max_record_bytes;
  return log_options;
}

}  // namespace

std::string DurableDatabase::SnapshotPath(const std::string& dir, const std::string& name) {
  return (std::filesystem::path(dir) / (name + ".hbrbdb")).string();
}

std::string DurableDatabase::LogPath(const std::string& dir, const std::string& name) {
  return (std::filesystem::path(dir) / (name + ".wal")).string();
}

DurableDatabase::DurableDatabase(std::string dir, std::string name,
                                 const DurabilityOptions& options)
    : dir_(std::move(dir)), name_(std::move(name)), options_(options) {}

DurableDatabase::~DurableDatabase() {
  dropped_ = true;  // No compaction from the callbacks the log still delivers.
  if (database_) database_->SetMutationListener(nullptr);
  log_.reset();  // Delivers them while every member is alive.
}

std::shared_ptr<DurableDatabase> DurableDatabase::Create(const std::string& dir,
                                                         const std::string& name,
                                                         std::uint32_t vocabulary_checksum,
                                                         ScoringType scoring,
                                                         const DurabilityOptions& options) {
  const std::string snapshot = SnapshotPath(dir, name);
  struct stat info {};
  if (::stat(snapshot.c_str(), &info) == 0) {
    throw Error(ErrorCode::kAlreadyExists, snapshot + ": a database snapshot already exists");
  }
  std::shared_ptr<DurableDatabase> durable(new DurableDatabase(dir, name, options));
  durable->database_ = std::make_unique<Database>(vocabulary_checksum, scoring);
  // An orphan log (a drop interrupted after its snapshot went) is emptied
  // before the snapshot appears, so it can never be replayed into this one.
  durable->log_ = RecordLog::Open(
      LogPath(dir, name), LogOptions(options), [](std::string_view) {}, nullptr);
  durable->log_->Reset();
  const std::vector<std::uint8_t> bytes = durable->database_->Serialize();
  WriteFileAtomically(snapshot, bytes.data(), bytes.size());
  durable->snapshot_bytes_ = bytes.size();
  durable->database_->SetMutationListener(durable.get());
  return durable;
}

std::shared_ptr<DurableDatabase> DurableDatabase::Open(const std::string& dir,
                                                       const std::string& name,
                                                       const DurabilityOptions& options,
                                                       DatabaseRecovery* recovery) {
  DatabaseRecovery found;
  found.snapshot_path = SnapshotPath(dir, name);
  const std::vector<std::uint8_t> bytes = ReadFileBytes(found.snapshot_path);
  std::shared_ptr<DurableDatabase> durable(new DurableDatabase(dir, name, options));
  durable->database_ = Database::Deserialize(bytes.data(), bytes.size(), found.snapshot_path);
  durable->snapshot_bytes_ = bytes.size();
  found.snapshot_entries = durable->database_->size();

  Database& database = *durable->database_;
  const std::string log_path = LogPath(dir, name);
  std::size_t record_index = 0;
  auto replay = [&](std::string_view payload) {
    ByteReader reader(payload, log_path + ": record " + std::to_string(record_index++));
    const auto expect_end = [&reader] {
      if (reader.remaining() != 0) reader.Fail("trailing bytes");
    };
    const auto type = reader.U8("type");
    const auto id = reader.U64("entry id");
    bool applied = false;
    if (type == kAddRecord) {
      EntryMetadata metadata;
      metadata.timestamp = reader.F64("timestamp");
      metadata.data = reader.SizedString("metadata");
      std::string geometry = reader.SizedString("geometry");
      const auto words = reader.U32("word count");
      if (std::uint64_t{words} * 12 > payload.size()) reader.Fail("word count too large");
      BowVector bow(words);
      for (BowEntry& word : bow) {
        word.word = reader.U32("word id");
        word.value = reader.F64("word value");
      }
      expect_end();
      try {
        applied = database.RestoreAdd(id, std::move(bow), std::move(metadata), std::move(geometry));
      } catch (const Error& e) {
        reader.Fail(e.what());
      }
      if (applied) ++found.replayed_adds;
    } else if (type == kEraseRecord) {
      expect_end();
      applied = database.RestoreErase(id);
      if (applied) ++found.replayed_erases;
    } else {
      reader.Fail("unknown record type " + std::to_string(type));
    }
    if (!applied) ++found.skipped_records;
  };
  durable->log_ = RecordLog::Open(log_path, LogOptions(options), replay, &found.log);
  database.SetMutationListener(durable.get());
  if (recovery) *recovery = std::move(found);
  return durable;
}

void DurableDatabase::Remove(const std::string& dir, const std::string& name) {
  for (const std::string& path : {SnapshotPath(dir, name), LogPath(dir, name)}) {
    if (::unlink(path.c_str()) != 0 && errno != ENOENT) {
      throw Error(ErrorCode::kIo, path + ": cannot remove: " + std::strerror(errno));
    }
  }
}

std::shared_ptr<Database> DurableDatabase::database() {
  return std::shared_ptr<Database>(shared_from_this(), database_.get());
}

void DurableDatabase::MarkDropped() {
  // Waits for a compaction in progress: none may write a snapshot afterwards.
  std::lock_guard lock(compaction_mutex_);
  dropped_ = true;
}

void DurableDatabase::CheckWritable() const {
  if (dropped_) throw Error(ErrorCode::kNotFound, "database '" + name_ + "' was dropped or closed");
}

std::uint64_t DurableDatabase::OnAdd(EntryId id, const BowVector& bow,
                                     const EntryMetadata& metadata, const std::string& geometry) {
  CheckWritable();
  ByteWriter record(1 + 8 + 8 + 12 + metadata.data.size() + geometry.size() + 12 * bow.size());
  record.U8(kAddRecord);
  record.U64(id);
  record.F64(metadata.timestamp);
  record.SizedString(metadata.data);
  record.SizedString(geometry);
  record.U32(static_cast<std::uint32_t>(bow.size()));
  for (const BowEntry& word : bow) {
    record.U32(word.word);
    record.F64(word.value);
  }
  return log_->Append(AsStringView(record.bytes()));
}

std::uint64_t DurableDatabase::OnErase(EntryId id) {
  CheckWritable();
  ByteWriter record(9);
  record.U8(kEraseRecord);
  record.U64(id);
  return log_->Append(AsStringView(record.bytes()));
}

void DurableDatabase::Commit(std::uint64_t ticket) {
  log_->WaitDurable(ticket);
  CompactIfDue();
}

void DurableDatabase::CommitDeferred(std::uint64_t ticket,
                                     std::function<void(std::exception_ptr)> done) {
  log_->WhenDurable(ticket, [this, done = std::move(done)](std::exception_ptr failure) {
    done(failure);
    if (!failure) CompactIfDue();
  });
}

void DurableDatabase::CompactIfDue() {
  if (dropped_) return;
  const std::uint64_t size = log_->size_bytes();
  if (size <= options_.compact_log_bytes || size <= snapshot_bytes_) return;
  std::unique_lock lock(compaction_mutex_, std::try_to_lock);
  if (!lock.owns_lock()) return;  // Another thread is compacting.
  std::string failure;
  try {
    CompactLocked();
  } catch (const Error& e) {
    // The mutation is durable in the log regardless; the next one retries.
    failure = e.what();
  }
  std::lock_guard error_lock(error_mutex_);
  compaction_error_ = failure;
}

void DurableDatabase::Compact() {
  std::lock_guard lock(compaction_mutex_);
  CompactLocked();
}

void DurableDatabase::CompactLocked() {
  if (dropped_) return;
  database_->Checkpoint([&](const std::vector<std::uint8_t>& snapshot) {
    if (log_->size_bytes() == 0 && snapshot.size() == snapshot_bytes_) return;
    WriteFileAtomically(SnapshotPath(dir_, name_), snapshot.data(), snapshot.size());
    snapshot_bytes_ = snapshot.size();
    log_->Reset();
  });
}

std::uint64_t DurableDatabase::log_bytes() const { return log_->size_bytes(); }

std::uint64_t DurableDatabase::snapshot_bytes() const { return snapshot_bytes_; }

std::string DurableDatabase::compaction_error() const {
  std::lock_guard lock(error_mutex_);
  return compaction_error_;
}

}  // namespace hbrb
