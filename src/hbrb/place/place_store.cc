#include "hbrb/place/place_store.h"

#include <sys/resource.h>
#include <sys/stat.h>
#include <sys/syscall.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <string_view>
#include <thread>
#include <utility>

#include "hbrb/util/bytes.h"
#include "hbrb/util/error.h"
#include "hbrb/util/files.h"

namespace hbrb {
namespace {

// Log record payloads, little-endian. Add: u8 1, u64 id, f64 timestamp,
// u32 + metadata bytes, u32 + geometry bytes, u32 word count, (u32 word,
// f64 value) per word. Erase: u8 2, u64 id.
constexpr std::uint8_t kAddRecord = 1;
constexpr std::uint8_t kEraseRecord = 2;
constexpr std::size_t kRecordIdOffset = 1;

RecordLogOptions LogOptions(const PlaceStoreOptions& options) {
  RecordLogOptions log_options;
  log_options.sync = options.sync;
  log_options.max_record_bytes = options.max_record_bytes;
  return log_options;
}

bool FileExists(const std::string& path) {
  struct stat info {};
  return ::stat(path.c_str(), &info) == 0;
}

void RemoveFile(const std::string& path) {
  if (::unlink(path.c_str()) != 0 && errno != ENOENT) {
    throw Error(ErrorCode::kIo, path + ": cannot remove: " + std::strerror(errno));
  }
}

// Waits for `sequence` of `log` (null: nothing to wait for).
void WaitFor(const std::shared_ptr<RecordLog>& log, std::uint64_t sequence) {
  if (log) log->WaitDurable(sequence);
}

void CallWhenDurable(const std::shared_ptr<RecordLog>& log, std::uint64_t sequence, EntryId id,
                     PlaceStore::CommitCallback committed) {
  if (!log) {
    committed(id, nullptr);
    return;
  }
  log->WhenDurable(sequence, [id, committed = std::move(committed)](std::exception_ptr failure) {
    committed(id, failure);
  });
}

}  // namespace

void PlaceStoreOptions::Check() const {
  auto out_of_range = [](const std::string& field, std::uint64_t value, const std::string& range) {
    throw Error(ErrorCode::kInvalidArgument,
                "place store " + field + " " + std::to_string(value) + " out of range " + range);
  };
  if (max_record_bytes < 1024 || max_record_bytes > (1u << 30)) {
    out_of_range("max_record_bytes", max_record_bytes, "1024..1073741824");
  }
  if (max_entries < 1 || max_entries > kMaxEntryId) {
    out_of_range("max_entries", max_entries, "1.." + std::to_string(kMaxEntryId));
  }
  if (max_metadata_bytes > max_record_bytes / 2) {
    out_of_range("max_metadata_bytes", max_metadata_bytes,
                 "0..max_record_bytes/2 (" + std::to_string(max_record_bytes / 2) + ")");
  }
  if (compact_log_bytes < 4096) out_of_range("compact_log_bytes", compact_log_bytes, ">= 4096");
}

void CompactionOptions::Check() const {
  if (write_piece_bytes < 4096 || write_piece_bytes > (std::size_t{1} << 30)) {
    throw Error(ErrorCode::kInvalidArgument, "compaction write_piece_bytes " +
                                                 std::to_string(write_piece_bytes) +
                                                 " out of range 4096..1073741824");
  }
  if (max_yield_ms > 10'000) {
    throw Error(
        ErrorCode::kInvalidArgument,
        "compaction max_yield_ms " + std::to_string(max_yield_ms) + " out of range 0..10000");
  }
  if (max_bytes_per_second != 0 && max_bytes_per_second < (1u << 20)) {
    throw Error(ErrorCode::kInvalidArgument, "compaction max_bytes_per_second " +
                                                 std::to_string(max_bytes_per_second) +
                                                 " out of range: 0 (no limit) or at least 1048576");
  }
}

namespace {

// Lowers the calling thread's CPU priority to nice 10 (never raising it) and
// its I/O priority to the lowest of the best-effort class (not the idle
// class: the journal commits every fsync waits on may wait on this thread's
// writes). Returns what it got.
std::string LowerThisThreadsPriority() {
#ifdef __linux__
  const auto tid = static_cast<id_t>(::syscall(SYS_gettid));
  std::string got;
  errno = 0;
  const int nice = ::getpriority(PRIO_PROCESS, tid);
  if (errno == 0 && ::setpriority(PRIO_PROCESS, tid, std::max(nice, 10)) == 0) {
    got = "nice " + std::to_string(std::max(nice, 10));
  } else {
    got = std::string("process's nice (setpriority: ") + std::strerror(errno) + ")";
  }
  constexpr int kWhoProcess = 1;       // IOPRIO_WHO_PROCESS: a thread id.
  constexpr int kClassBestEffort = 2;  // IOPRIO_CLASS_BE.
  constexpr int kClassShift = 13;
  constexpr int kLowestLevel = 7;
  if (::syscall(SYS_ioprio_set, kWhoProcess, tid,
                (kClassBestEffort << kClassShift) | kLowestLevel) == 0) {
    got += ", best-effort I/O level 7";
  } else {
    got += std::string(", process's I/O priority (ioprio_set: ") + std::strerror(errno) + ")";
  }
  return got;
#else
  return "process's priority (lowering it is implemented for Linux only)";
#endif
}

// Paces a snapshot's pieces: steps aside for pending log syncs and keeps to
// the byte rate.
class SnapshotPacer {
 public:
  SnapshotPacer(const CompactionOptions& options, LogResources* logs)
      : options_(options), logs_(logs), start_(std::chrono::steady_clock::now()) {}

  void BeforePiece(std::size_t bytes) {
    if (options_.max_yield_ms > 0 && logs_ != nullptr) {
      logs_->WaitForPendingSyncs(std::chrono::milliseconds(options_.max_yield_ms));
    }
    if (options_.max_bytes_per_second > 0) {
      const std::chrono::duration<double> due(static_cast<double>(written_) /
                                              static_cast<double>(options_.max_bytes_per_second));
      std::this_thread::sleep_until(
          start_ + std::chrono::duration_cast<std::chrono::steady_clock::duration>(due));
    }
    written_ += bytes;
  }

 private:
  const CompactionOptions& options_;
  LogResources* const logs_;
  const std::chrono::steady_clock::time_point start_;
  std::uint64_t written_ = 0;
};

}  // namespace

// ---- StoreResources ---------------------------------------------------------

StoreResources::StoreResources(const LogResourcesOptions& log_options,
                               const CompactionOptions& compaction)
    : logs_(std::make_shared<LogResources>(log_options)), compaction_(compaction) {
  compaction_.Check();
  thread_ = std::thread([this] { CompactionLoop(); });
  // Once the thread has set its priority, priority() says what it got.
  std::unique_lock lock(mutex_);
  idle_.wait(lock, [this] { return !priority_.empty(); });
}

std::string StoreResources::priority() const {
  std::lock_guard lock(mutex_);
  return priority_;
}

StoreResources::~StoreResources() {
  {
    std::lock_guard lock(mutex_);
    stopping_ = true;
    queue_.clear();
  }
  work_.notify_all();
  thread_.join();
}

std::shared_ptr<StoreResources> StoreResources::Default() {
  static const std::shared_ptr<StoreResources> resources = std::make_shared<StoreResources>();
  return resources;
}

void StoreResources::ScheduleCompaction(std::weak_ptr<PlaceStore> store) {
  {
    std::lock_guard lock(mutex_);
    if (stopping_) return;
    queue_.push_back(std::move(store));
  }
  work_.notify_one();
}

void StoreResources::WaitIdle() {
  std::unique_lock lock(mutex_);
  idle_.wait(lock, [this] { return queue_.empty() && !busy_; });
}

void StoreResources::CompactionLoop() {
  const std::string priority = compaction_.background_priority ? LowerThisThreadsPriority()
                                                               : std::string("process's priority");
  std::unique_lock lock(mutex_);
  priority_ = priority;
  idle_.notify_all();
  while (true) {
    work_.wait(lock, [this] { return stopping_ || !queue_.empty(); });
    if (stopping_) break;
    std::shared_ptr<PlaceStore> store = queue_.front().lock();
    queue_.pop_front();
    busy_ = true;
    lock.unlock();
    if (store) {
      store->RunScheduledCompaction();
      store.reset();  // May be the last owner: destroyed outside the lock.
    }
    lock.lock();
    busy_ = false;
    if (queue_.empty()) idle_.notify_all();
  }
  busy_ = false;
  idle_.notify_all();
}

// ---- PlaceStore -------------------------------------------------------------

std::string PlaceStore::SnapshotPath(const std::string& dir, const std::string& name) {
  return (std::filesystem::path(dir) / (name + ".hbrbdb")).string();
}

std::string PlaceStore::LogPath(const std::string& dir, const std::string& name) {
  return (std::filesystem::path(dir) / (name + ".wal")).string();
}

std::string PlaceStore::NextLogPath(const std::string& dir, const std::string& name) {
  return (std::filesystem::path(dir) / (name + ".wal.next")).string();
}

PlaceStore::PlaceStore(std::uint32_t vocabulary_checksum, ScoringType scoring,
                       const PlaceStoreOptions& options)
    : PlaceStore(std::make_unique<PlaceIndex>(vocabulary_checksum, scoring), "", "", options,
                 nullptr) {}

PlaceStore::PlaceStore(std::unique_ptr<PlaceIndex> index, std::string dir, std::string name,
                       const PlaceStoreOptions& options, std::shared_ptr<StoreResources> resources)
    : index_(std::move(index)),
      dir_(std::move(dir)),
      name_(std::move(name)),
      options_(options),
      resources_(std::move(resources)) {
  options_.Check();
  next_id_ = index_->next_id();
}

PlaceStore::~PlaceStore() = default;

std::shared_ptr<PlaceStore> PlaceStore::Create(const std::string& dir, const std::string& name,
                                               std::uint32_t vocabulary_checksum,
                                               ScoringType scoring,
                                               const PlaceStoreOptions& options,
                                               std::shared_ptr<StoreResources> resources) {
  options.Check();
  if (!resources) resources = StoreResources::Default();
  const std::string snapshot = SnapshotPath(dir, name);
  if (FileExists(snapshot)) {
    throw Error(ErrorCode::kAlreadyExists, snapshot + ": a database snapshot already exists");
  }
  // Logs of an interrupted drop go before the snapshot appears, so they can
  // never be replayed into this database.
  RemoveFile(NextLogPath(dir, name));
  RemoveFile(LogPath(dir, name));
  std::shared_ptr<PlaceStore> store(new PlaceStore(
      std::make_unique<PlaceIndex>(vocabulary_checksum, scoring), dir, name, options, resources));
  store->log_ = RecordLog::Open(
      LogPath(dir, name), LogOptions(options), [](std::string_view) {}, nullptr, resources->logs());
  store->WriteSnapshot(0);
  return store;
}

void PlaceStore::Replay(std::string_view payload, const std::string& path, std::size_t record,
                        std::uint64_t offset, StoreRecovery* found) {
  ByteReader reader(payload, path + ": record " + std::to_string(record));
  const auto expect_end = [&reader] {
    if (reader.remaining() != 0) reader.Fail("trailing bytes");
  };
  const auto type = reader.U8("type");
  const auto id = reader.U64("entry id");
  if (id > kMaxEntryId) reader.Fail("entry id " + std::to_string(id) + " out of range");
  bool applied = false;
  if (type == kAddRecord) {
    auto entry = std::make_shared<PlaceEntry>();
    entry->metadata.timestamp = reader.F64("timestamp");
    entry->metadata.data = reader.SizedString("metadata");
    entry->geometry = reader.SizedString("geometry");
    const auto words = reader.U32("word count");
    if (std::uint64_t{words} * 12 > reader.remaining()) {
      reader.Fail("word count " + std::to_string(words) + " runs past the end of the record");
    }
    const std::uint64_t words_offset = offset + reader.offset();
    entry->bow.resize(words);
    for (std::size_t i = 0; i < words; ++i) {
      BowEntry& word = entry->bow[i];
      word.word = reader.U32("word id");
      word.value = reader.F64("word value");
      if (word.word >= word_limit_) {
        char vocabulary[16];
        std::snprintf(vocabulary, sizeof(vocabulary), "%08x", index_->vocabulary_checksum());
        ThrowCorruptAt(path, words_offset + 12 * i,
                       "record " + std::to_string(record) + ": word id " +
                           std::to_string(word.word) + " beyond the " +
                           std::to_string(word_limit_) + " words of " +
                           (word_limit_ == kMaxWords ? std::string("the largest vocabulary")
                                                     : "vocabulary " + std::string(vocabulary)));
      }
    }
    expect_end();
    try {
      ValidateBow(entry->bow);
    } catch (const Error& e) {
      reader.Fail(e.what());
    }
    if (words > 0 && (!found->largest_word || entry->bow.back().word > found->largest_word->id)) {
      found->largest_word =
          StoredWord{entry->bow.back().word,
                     path + ": offset " + std::to_string(words_offset + 12 * (words - 1))};
    }
    // Idempotent over a snapshot taken at any point of the log: an add below
    // the next id is already there (or erased since).
    if (id >= next_id_) {
      replayed_adds_.emplace_back(id, std::move(entry));
      next_id_ = id + 1;
      applied = true;
      ++found->replayed_adds;
    }
  } else if (type == kEraseRecord) {
    expect_end();
    IndexReplayedAdds();  // The entry may be among them.
    applied = index_->Erase(id);
    if (applied) ++found->replayed_erases;
  } else {
    reader.Fail("unknown record type " + std::to_string(type));
  }
  if (!applied) ++found->skipped_records;
}

void PlaceStore::IndexReplayedAdds() {
  index_->InsertBatch(std::move(replayed_adds_));
  replayed_adds_.clear();
}

std::shared_ptr<PlaceStore> PlaceStore::Open(const std::string& dir, const std::string& name,
                                             const PlaceStoreOptions& options,
                                             std::shared_ptr<StoreResources> resources,
                                             StoreRecovery* recovery,
                                             const std::optional<VocabularyWords>& vocabulary) {
  options.Check();
  if (!resources) resources = StoreResources::Default();
  StoreRecovery found;
  found.snapshot_path = SnapshotPath(dir, name);
  std::unique_ptr<PlaceIndex> index;
  std::uint64_t snapshot_size = 0;
  {
    const MappedFile snapshot(found.snapshot_path);
    snapshot_size = snapshot.size();
    index = DecodeSnapshot(snapshot.data(), snapshot.size(), found.snapshot_path, vocabulary,
                           &found.largest_word);
  }
  found.snapshot_entries = index->size();
  const std::uint32_t word_limit = WordLimit(vocabulary, index->vocabulary_checksum());
  std::shared_ptr<PlaceStore> store(
      new PlaceStore(std::move(index), dir, name, options, resources));
  store->snapshot_bytes_ = snapshot_size;
  store->word_limit_ = word_limit;

  auto replay_into = [&](const std::string& path) {
    std::size_t record = 0;
    std::uint64_t offset = 0;  // The log's framing: u32 length, u32 CRC, payload.
    return [&, path, record, offset](std::string_view payload) mutable {
      store->Replay(payload, path, record++, offset + 8, &found);
      offset += 8 + payload.size();
    };
  };
  const std::string log_path = LogPath(dir, name);
  const std::string next_path = NextLogPath(dir, name);
  store->log_ = RecordLog::Open(log_path, LogOptions(options), replay_into(log_path), &found.log,
                                resources->logs());
  store->IndexReplayedAdds();
  if (FileExists(next_path)) {
    // A compaction was interrupted: its newer segment holds the mutations
    // after its snapshot point. Replayed, then folded into a snapshot so that
    // one log remains.
    RecoveryReport next_report;
    RecordLog::Open(next_path, LogOptions(options), replay_into(next_path), &next_report,
                    resources->logs());
    store->IndexReplayedAdds();
    found.next_log = next_report;
    store->WriteSnapshot(store->next_id_);
    RemoveFile(next_path);
    store->log_.reset();
    RemoveFile(log_path);
    store->log_ = RecordLog::Open(
        log_path, LogOptions(options), [](std::string_view) {}, nullptr, resources->logs());
  }
  store->largest_stored_word_ = found.largest_word;
  if (recovery) *recovery = std::move(found);
  return store;
}

void PlaceStore::Remove(const std::string& dir, const std::string& name) {
  for (const std::string& path :
       {SnapshotPath(dir, name), LogPath(dir, name), NextLogPath(dir, name)}) {
    RemoveFile(path);
  }
}

void PlaceStore::CheckOpenLocked() const {
  if (closed_) {
    throw Error(ErrorCode::kNotFound, "database '" + name_ + "' was dropped or closed");
  }
}

EntryId PlaceStore::next_id() const {
  std::lock_guard lock(write_mutex_);
  return next_id_;
}

std::optional<std::string> PlaceStore::Geometry(EntryId id) const {
  const PlaceEntryPtr entry = index_->Find(id);
  if (!entry) return std::nullopt;
  return entry->geometry;
}

EntryId PlaceStore::ApplyAdd(BowVector bow, EntryMetadata metadata, std::string geometry,
                             std::shared_ptr<RecordLog>* log, std::uint64_t* sequence) {
  ValidateBow(bow, word_limit_);
  if (metadata.data.size() > options_.max_metadata_bytes) {
    throw Error(ErrorCode::kResourceExhausted,
                "entry metadata of " + std::to_string(metadata.data.size()) +
                    " bytes exceeds the limit of " + std::to_string(options_.max_metadata_bytes) +
                    " bytes (max_metadata_bytes)");
  }
  // Encoded before the lock; only the id is written under it.
  ByteWriter record;
  if (!dir_.empty()) {
    record = ByteWriter(1 + 8 + 8 + 12 + metadata.data.size() + geometry.size() + 12 * bow.size());
    record.U8(kAddRecord);
    record.U64(0);
    record.F64(metadata.timestamp);
    record.SizedString(metadata.data);
    record.SizedString(geometry);
    record.U32(static_cast<std::uint32_t>(bow.size()));
    for (const BowEntry& word : bow) {
      record.U32(word.word);
      record.F64(word.value);
    }
  }
  auto entry = std::make_shared<PlaceEntry>(
      PlaceEntry{std::move(bow), std::move(metadata), std::move(geometry)});
  EntryId id = 0;
  {
    std::lock_guard lock(write_mutex_);
    CheckOpenLocked();
    if (index_->size() >= options_.max_entries) {
      throw Error(ErrorCode::kResourceExhausted, "database '" + name_ + "' holds " +
                                                     std::to_string(index_->size()) +
                                                     " entries, the limit (max_entries " +
                                                     std::to_string(options_.max_entries) + ")");
    }
    id = next_id_;
    if (id > kMaxEntryId) {
      throw Error(ErrorCode::kResourceExhausted,
                  "database: entry ids are exhausted (" + std::to_string(kMaxEntryId) + ")");
    }
    if (log_) {
      std::vector<std::uint8_t> bytes = record.Take();
      std::memcpy(bytes.data() + kRecordIdOffset, &id, sizeof(id));
      *sequence = log_->Append(AsStringView(bytes));
      *log = log_;
    }
    index_->Insert(id, std::move(entry));
    next_id_ = id + 1;
  }
  MaybeScheduleCompaction();
  return id;
}

void PlaceStore::ApplyErase(EntryId id, std::shared_ptr<RecordLog>* log, std::uint64_t* sequence) {
  {
    std::lock_guard lock(write_mutex_);
    CheckOpenLocked();
    if (!index_->Contains(id)) {
      throw Error(ErrorCode::kNotFound, "entry " + std::to_string(id) + " does not exist");
    }
    if (log_) {
      ByteWriter record(9);
      record.U8(kEraseRecord);
      record.U64(id);
      *sequence = log_->Append(AsStringView(record.bytes()));
      *log = log_;
    }
    index_->Erase(id);
  }
  MaybeScheduleCompaction();
}

EntryId PlaceStore::Add(BowVector bow, EntryMetadata metadata, std::string geometry) {
  std::shared_ptr<RecordLog> log;
  std::uint64_t sequence = 0;
  const EntryId id =
      ApplyAdd(std::move(bow), std::move(metadata), std::move(geometry), &log, &sequence);
  WaitFor(log, sequence);
  return id;
}

void PlaceStore::Erase(EntryId id) {
  std::shared_ptr<RecordLog> log;
  std::uint64_t sequence = 0;
  ApplyErase(id, &log, &sequence);
  WaitFor(log, sequence);
}

EntryId PlaceStore::AddDeferred(BowVector bow, EntryMetadata metadata, std::string geometry,
                                CommitCallback committed) {
  std::shared_ptr<RecordLog> log;
  std::uint64_t sequence = 0;
  const EntryId id =
      ApplyAdd(std::move(bow), std::move(metadata), std::move(geometry), &log, &sequence);
  CallWhenDurable(log, sequence, id, std::move(committed));
  return id;
}

void PlaceStore::EraseDeferred(EntryId id, CommitCallback committed) {
  std::shared_ptr<RecordLog> log;
  std::uint64_t sequence = 0;
  ApplyErase(id, &log, &sequence);
  CallWhenDurable(log, sequence, id, std::move(committed));
}

std::uint64_t PlaceStore::log_bytes() const {
  std::lock_guard lock(write_mutex_);
  return log_ ? log_->size_bytes() : 0;
}

std::string PlaceStore::compaction_error() const {
  std::lock_guard lock(error_mutex_);
  return compaction_error_;
}

void PlaceStore::MaybeScheduleCompaction() {
  if (dir_.empty() || compaction_scheduled_) return;
  if (log_bytes() <= options_.compact_log_bytes || log_bytes() <= snapshot_bytes_) return;
  if (compaction_scheduled_.exchange(true)) return;
  resources_->ScheduleCompaction(weak_from_this());
}

void PlaceStore::RunScheduledCompaction() {
  std::string failure;
  {
    std::lock_guard lock(compaction_mutex_);
    compaction_scheduled_ = false;
    try {
      CompactLocked();
    } catch (const std::exception& e) {
      // Every mutation stays durable in the log; the next one retries.
      failure = e.what();
    }
  }
  std::lock_guard error_lock(error_mutex_);
  compaction_error_ = failure;
}

void PlaceStore::Compact() {
  std::lock_guard lock(compaction_mutex_);
  CompactLocked();
}

void PlaceStore::CompactInBackground() {
  if (dir_.empty() || compaction_scheduled_.exchange(true)) return;
  resources_->ScheduleCompaction(weak_from_this());
}

void PlaceStore::WriteSnapshot(EntryId end) {
  const CompactionOptions& pace = resources_->compaction_options();
  AtomicFileWriter file(SnapshotPath(dir_, name_), pace.write_piece_bytes);
  SnapshotPacer pacer(pace, resources_->logs().get());
  SnapshotEncoder encoder(
      [&](const std::uint8_t* data, std::size_t size) {
        while (size > 0) {
          const std::size_t piece = std::min(size, pace.write_piece_bytes);
          pacer.BeforePiece(piece);
          file.Append(data, piece);
          data += piece;
          size -= piece;
        }
      },
      index_->vocabulary_checksum(), index_->scoring(), end);
  EncodeSnapshot(*index_, end, encoder);
  encoder.Finish();
  file.Commit();
  snapshot_bytes_ = encoder.bytes();
}

void PlaceStore::CompactLocked() {
  if (dir_.empty()) return;
  const std::string next_path = NextLogPath(dir_, name_);
  if (!pending_segment_) {
    {
      std::lock_guard lock(write_mutex_);
      if (closed_ || log_->size_bytes() == 0) return;
    }
    // 1. A new, empty segment (its directory entry durable) before any writer
    //    is held.
    RemoveFile(next_path);
    std::shared_ptr<RecordLog> next = RecordLog::Open(
        next_path, LogOptions(options_), [](std::string_view) {}, nullptr, resources_->logs());
    // 2. The snapshot point: a pointer swap under the writers' lock. The old
    //    segment's records still waiting for their sync get it from the old
    //    log object, which they hold.
    std::lock_guard lock(write_mutex_);
    if (closed_) {
      next.reset();
      RemoveFile(next_path);
      return;
    }
    log_ = std::move(next);
    pending_end_ = next_id_;
    pending_segment_ = true;
  }
  // 3. The snapshot of every entry below the point, streamed from the live
  //    index. Should it fail, both segments stay (recovery replays both) and
  //    the next compaction resumes here.
  WriteSnapshot(pending_end_);
  // 4. The new segment takes the log's name, replacing the old one.
  log_->RenameTo(LogPath(dir_, name_));
  pending_segment_ = false;
  ++compactions_;
  ++resources_->compactions_;
}

void PlaceStore::Close() {
  {
    std::lock_guard lock(write_mutex_);
    closed_ = true;
  }
  std::lock_guard lock(compaction_mutex_);  // Waits for one in progress.
}

std::vector<std::uint8_t> PlaceStore::Serialize() const {
  std::vector<std::uint8_t> bytes;
  const EntryId end = next_id();
  SnapshotEncoder encoder(
      [&bytes](const std::uint8_t* data, std::size_t size) {
        bytes.insert(bytes.end(), data, data + size);
      },
      index_->vocabulary_checksum(), index_->scoring(), end);
  EncodeSnapshot(*index_, end, encoder);
  encoder.Finish();
  return bytes;
}

std::shared_ptr<PlaceStore> PlaceStore::Deserialize(const std::uint8_t* data, std::size_t size,
                                                    const std::string& source,
                                                    const PlaceStoreOptions& options) {
  return std::shared_ptr<PlaceStore>(
      new PlaceStore(DecodeSnapshot(data, size, source), "", "", options, nullptr));
}

}  // namespace hbrb
