// libFuzzer target: place database snapshots, write-ahead log recovery and
// frame geometry. Each either throws hbrb::Error or yields state that
// survives its writer unchanged.
#include <unistd.h>

#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <string>
#include <system_error>

#include "fuzz_common.h"
#include "hbrb/loops/loop_detector.h"
#include "hbrb/place/place_store.h"

namespace {

using hbrb::fuzzing::Check;

// HBRB_FUZZ_VERBOSE=1 prints what each part made of the input (to check seeds).
bool Verbose() {
  static const bool verbose = std::getenv("HBRB_FUZZ_VERBOSE") != nullptr;
  return verbose;
}

void Refused(const char* part, const hbrb::Error& e) {
  if (Verbose()) std::fprintf(stderr, "fuzz_database: %s refused: %s\n", part, e.what());
}

void FuzzSnapshot(const std::uint8_t* data, std::size_t size) {
  std::shared_ptr<hbrb::PlaceStore> database;
  try {
    database = hbrb::PlaceStore::Deserialize(data, size, "fuzz");
  } catch (const hbrb::Error& e) {
    Refused("snapshot", e);
    return;
  }
  if (Verbose()) {
    std::fprintf(stderr, "fuzz_database: snapshot of %zu entries\n", database->size());
  }
  // Written again (as the current version) and read back: the same bytes.
  const std::vector<std::uint8_t> first = database->Serialize();
  const auto again = hbrb::PlaceStore::Deserialize(first.data(), first.size(), "fuzz again");
  Check(again->Serialize() == first);
  Check(again->size() == database->size() && again->next_id() == database->next_id());
}

void FuzzGeometry(const std::uint8_t* data, std::size_t size) {
  hbrb::Frame frame;
  try {
    frame = hbrb::DecodeFrameGeometry(std::string_view(reinterpret_cast<const char*>(data), size),
                                      "fuzz");
  } catch (const hbrb::Error& e) {
    Refused("geometry", e);
    return;
  }
  if (Verbose()) {
    std::fprintf(stderr, "fuzz_database: geometry of %zu keypoints\n", frame.keypoints.size());
  }
  Check(frame.descriptors.size() == frame.keypoints.size() * hbrb::kDescriptorBytes);
  const hbrb::Frame again = hbrb::DecodeFrameGeometry(hbrb::EncodeFrameGeometry(frame), "again");
  // Time stamps compared bit for bit: a stored NaN comes back as the same NaN.
  Check(again.descriptors == frame.descriptors &&
        again.timestamp.has_value() == frame.timestamp.has_value() &&
        (!frame.timestamp.has_value() ||
         std::memcmp(&*again.timestamp, &*frame.timestamp, sizeof(double)) == 0));
}

// The input as the log of an empty database: recovery keeps a prefix of
// valid records or fails with hbrb::Error, and what it kept reopens the same.
void FuzzLogRecovery(const std::uint8_t* data, std::size_t size) {
  const std::string& dir = hbrb::fuzzing::ScratchDirectory("database");
  hbrb::PlaceStore::Remove(dir, "db");
  { hbrb::PlaceStore::Create(dir, "db", 1, hbrb::ScoringType::kL1); }
  {
    std::ofstream log(hbrb::PlaceStore::LogPath(dir, "db"), std::ios::binary);
    log.write(reinterpret_cast<const char*>(data), static_cast<std::streamsize>(size));
  }
  hbrb::PlaceStoreOptions options;
  options.sync = hbrb::SyncPolicy::kNone;
  std::vector<std::uint8_t> recovered;
  hbrb::StoreRecovery recovery;
  try {
    auto durable = hbrb::PlaceStore::Open(dir, "db", options, nullptr, &recovery);
    recovered = durable->Serialize();
  } catch (const hbrb::Error& e) {
    Refused("log", e);
    return;
  }
  if (Verbose()) {
    std::fprintf(stderr, "fuzz_database: log of %zu records (%zu adds, %zu erases)\n",
                 recovery.log.records, recovery.replayed_adds, recovery.replayed_erases);
  }
  Check(recovery.log.valid_bytes + recovery.log.dropped_bytes == size);
  if (!recovery.log.saved_tail_path.empty()) std::remove(recovery.log.saved_tail_path.c_str());
  hbrb::StoreRecovery second;
  auto reopened = hbrb::PlaceStore::Open(dir, "db", options, nullptr, &second);
  Check(reopened->Serialize() == recovered);
  Check(second.log.dropped_bytes == 0);
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  FuzzSnapshot(data, size);
  FuzzGeometry(data, size);
  FuzzLogRecovery(data, size);
  return 0;
}
