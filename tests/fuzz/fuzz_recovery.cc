// libFuzzer target: PlaceStore::Open over a snapshot and a write-ahead
// log built from the input, the checksums computed here so that the fuzzer
// reaches the decoders behind them (docs/formats.md sections 3 and 4).
//
// Input layout:
//   byte 0      flags (below)
//   bytes 1-2   u16 n: snapshot body length (clamped to what is left)
//   n bytes     snapshot body: everything after magic and version, before
//               the trailing checksum (vocabulary checksum, scoring, ...)
//   the rest    log records, each a u16 payload length m (clamped) and m
//               payload bytes; each is framed here (u32 length, CRC-32C)
// Flags:
//   bits 0-1    snapshot version 1..3 (checksum zlib CRC-32 or CRC-32C);
//               0: the snapshot of an empty database (the body is skipped)
//   bit 2       no snapshot file at all
//   bit 3       the last record is torn: its frame claims 8 bytes more
//   bit 4       the last record's checksum is wrong
//   bit 5       after a successful open: Compact, then reopen
//   bit 6       after a successful open: an add and an erase, then reopen
//   bit 7       max_record_bytes of 64 (larger records end the log)
//
// Every hbrb::Error is an answer; anything else (a crash, a sanitizer
// report, another exception, std::bad_alloc included, a failed check) is a
// finding.
#include <unistd.h>
#include <zlib.h>

#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <string>
#include <system_error>
#include <vector>

#include "fuzz_common.h"
#include "hbrb/place/place_store.h"
#include "hbrb/util/bytes.h"
#include "hbrb/util/crc32c.h"

namespace {

using hbrb::fuzzing::Check;

constexpr char kMagic[8] = {'H', 'B', 'R', 'B', 'P', 'D', 'B', '\0'};

// Bytes of the input, consumed front to back; reads past the end give zeros
// or fewer bytes.
class Input {
 public:
  Input(const std::uint8_t* data, std::size_t size) : data_(data), size_(size) {}
  std::size_t remaining() const { return size_ - offset_; }
  std::uint8_t U8() { return offset_ < size_ ? data_[offset_++] : 0; }
  std::uint16_t U16() {
    const std::uint16_t low = U8();
    return static_cast<std::uint16_t>(low | (U8() << 8));
  }
  // Up to n bytes.
  std::string_view Take(std::size_t n) {
    n = std::min(n, remaining());
    std::string_view bytes(reinterpret_cast<const char*>(data_ + offset_), n);
    offset_ += n;
    return bytes;
  }

 private:
  const std::uint8_t* data_;
  std::size_t size_;
  std::size_t offset_ = 0;
};

void WriteFile(const std::string& path, const std::vector<std::uint8_t>& bytes) {
  std::FILE* file = std::fopen(path.c_str(), "wb");
  if (file == nullptr) std::abort();
  if (!bytes.empty() && std::fwrite(bytes.data(), 1, bytes.size(), file) != bytes.size()) {
    std::abort();
  }
  if (std::fclose(file) != 0) std::abort();
}

// Removes every file of the directory (snapshots, logs, saved tails,
// temporaries).
void Clear(const std::string& dir) {
  for (const auto& file : std::filesystem::directory_iterator(dir)) {
    std::filesystem::remove(file.path());
  }
}

std::vector<std::uint8_t> MakeSnapshot(std::uint32_t version, std::string_view body) {
  hbrb::ByteWriter out;
  out.Bytes(kMagic, sizeof(kMagic));
  out.U32(version);
  out.Bytes(body.data(), body.size());
  const std::vector<std::uint8_t>& bytes = out.bytes();
  const std::uint32_t crc =
      version >= 3 ? hbrb::Crc32c(bytes.data(), bytes.size())
                   : static_cast<std::uint32_t>(crc32_z(0L, bytes.data(), bytes.size()));
  out.U32(crc);
  return out.Take();
}

// One framed record: u32 length, u32 CRC-32C of the length field and the
// payload, the payload.
void AppendRecord(hbrb::ByteWriter* log, std::string_view payload, bool torn, bool bad_crc) {
  const std::uint32_t length = static_cast<std::uint32_t>(payload.size()) + (torn ? 8 : 0);
  std::uint32_t crc = hbrb::Crc32c(&length, sizeof(length));
  crc = hbrb::Crc32c(payload.data(), payload.size(), crc);
  if (bad_crc) crc ^= 1;
  log->U32(length);
  log->U32(crc);
  log->Bytes(payload.data(), payload.size());
}

// HBRB_FUZZ_VERBOSE=1 prints what each input gave (to check seeds).
bool Verbose() {
  static const bool verbose = std::getenv("HBRB_FUZZ_VERBOSE") != nullptr;
  return verbose;
}

std::vector<std::uint8_t> Serialized(const std::shared_ptr<hbrb::PlaceStore>& durable) {
  return durable->Serialize();
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string& dir = hbrb::fuzzing::ScratchDirectory("recovery");
  Clear(dir);
  Input input(data, size);
  const std::uint8_t flags = input.U8();
  const std::uint32_t version = flags & 3u;
  const bool with_snapshot = (flags & 4u) == 0;
  const bool torn = (flags & 8u) != 0;
  const bool bad_crc = (flags & 16u) != 0;
  const bool compact = (flags & 32u) != 0;
  const bool mutate = (flags & 64u) != 0;

  const std::string_view body = input.Take(input.U16());
  std::vector<std::uint8_t> snapshot;
  if (version == 0) {
    snapshot = hbrb::PlaceStore(1, hbrb::ScoringType::kL1).Serialize();
  } else {
    snapshot = MakeSnapshot(version, body);
  }
  if (with_snapshot) {
    WriteFile(hbrb::PlaceStore::SnapshotPath(dir, "db"), snapshot);
  }

  std::vector<std::string_view> payloads;
  while (input.remaining() > 0) payloads.push_back(input.Take(input.U16()));
  hbrb::ByteWriter log;
  for (std::size_t i = 0; i < payloads.size(); ++i) {
    const bool last = i + 1 == payloads.size();
    AppendRecord(&log, payloads[i], last && torn, last && bad_crc);
  }
  WriteFile(hbrb::PlaceStore::LogPath(dir, "db"), log.bytes());

  hbrb::PlaceStoreOptions options;
  options.sync = hbrb::SyncPolicy::kNone;
  options.compact_log_bytes = std::uint64_t{1} << 40;  // Only when asked for.
  if ((flags & 128u) != 0) options.max_record_bytes = 64;

  std::shared_ptr<hbrb::PlaceStore> durable;
  hbrb::StoreRecovery recovery;
  try {
    durable = hbrb::PlaceStore::Open(dir, "db", options, nullptr, &recovery);
  } catch (const hbrb::Error& e) {
    if (Verbose()) std::fprintf(stderr, "fuzz_recovery: refused: %s\n", e.what());
    return 0;
  }
  if (Verbose()) {
    std::fprintf(stderr,
                 "fuzz_recovery: opened: %zu snapshot entries, %zu adds, %zu erases, %zu "
                 "skipped, %zu log records, %llu bytes dropped (%s)\n",
                 recovery.snapshot_entries, recovery.replayed_adds, recovery.replayed_erases,
                 recovery.skipped_records, recovery.log.records,
                 static_cast<unsigned long long>(recovery.log.dropped_bytes),
                 recovery.log.reason.c_str());
  }
  // The snapshot was read as it is, and the log kept a prefix of its bytes.
  Check(with_snapshot);
  const auto read = hbrb::PlaceStore::Deserialize(snapshot.data(), snapshot.size(), "snapshot");
  Check(recovery.snapshot_entries == read->size());
  Check(recovery.log.valid_bytes + recovery.log.dropped_bytes == log.size());
  Check(recovery.log.dropped_bytes == 0 || !recovery.log.reason.empty());
  Check(recovery.replayed_adds + recovery.replayed_erases + recovery.skipped_records ==
        recovery.log.records);
  Check(!(torn || bad_crc) || payloads.empty() || recovery.log.dropped_bytes > 0);
  std::vector<std::uint8_t> recovered = Serialized(durable);
  // The recovered state is itself a snapshot that reads back the same.
  Check(
      hbrb::PlaceStore::Deserialize(recovered.data(), recovered.size(), "recovered")->Serialize() ==
      recovered);

  if (mutate) {
    const auto database = durable;
    const hbrb::EntryId id = [&]() -> hbrb::EntryId {
      try {
        return database->Add({{3, 0.5}, {7, 0.5}}, {1.5, "fuzz"}, "");
      } catch (const hbrb::Error&) {
        return hbrb::kMaxEntryId + 1;  // Ids exhausted.
      }
    }();
    if (database->size() > 0 && database->Contains(id)) database->Erase(id);
    recovered = Serialized(durable);
  }
  if (compact) {
    durable->Compact();
    Check(durable->log_bytes() == 0);
    Check(Serialized(durable) == recovered);
  }
  durable.reset();

  // Reopened: the same database, nothing more dropped.
  hbrb::StoreRecovery second;
  const auto reopened = hbrb::PlaceStore::Open(dir, "db", options, nullptr, &second);
  Check(Serialized(reopened) == recovered);
  Check(second.log.dropped_bytes == 0);
  return 0;
}
