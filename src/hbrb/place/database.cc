#include "hbrb/place/database.h"

#include <zlib.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <mutex>

#include "hbrb/core/scoring.h"
#include "hbrb/util/bytes.h"
#include "hbrb/util/crc32c.h"
#include "hbrb/util/error.h"
#include "hbrb/util/limits.h"

namespace hbrb {
namespace {

constexpr char kSnapshotMagic[8] = {'H', 'B', 'R', 'B', 'P', 'D', 'B', '\0'};
// Version 2 added the per-entry geometry bytes; version 1 is still read.
// Version 3 checksums with CRC-32C; versions 1 (no geometry) and 2 carried
// zlib's CRC-32, still verified when they are read.
constexpr std::uint32_t kSnapshotVersion = 3;

void ValidateBow(const BowVector& bow) {
  for (std::size_t i = 0; i < bow.size(); ++i) {
    if (bow[i].word >= kMaxWords) {
      throw Error(ErrorCode::kInvalidArgument, "bow vector entry " + std::to_string(i) +
                                                   ": word id " + std::to_string(bow[i].word) +
                                                   " beyond the " + std::to_string(kMaxWords) +
                                                   " words of the largest vocabulary");
    }
    if (i > 0 && bow[i].word <= bow[i - 1].word) {
      throw Error(ErrorCode::kInvalidArgument, "bow vector entry " + std::to_string(i) +
                                                   ": word ids must be strictly increasing");
    }
    if (!std::isfinite(bow[i].value)) {
      throw Error(ErrorCode::kInvalidArgument,
                  "bow vector entry " + std::to_string(i) + ": value is not finite");
    }
  }
}

}  // namespace

Database::Database(std::uint32_t vocabulary_checksum, ScoringType scoring)
    : vocabulary_checksum_(vocabulary_checksum), scoring_(scoring) {}

void Database::InsertLocked(EntryId id, BowVector bow, EntryMetadata metadata,
                            std::string geometry) {
  const auto entry = static_cast<std::uint32_t>(id);
  // Each word touches two cold places, its list's header and its list's end:
  // both are fetched a few words ahead.
  constexpr std::size_t kHeaderAhead = 16;
  constexpr std::size_t kTailAhead = 8;
  const std::size_t n = bow.size();
  for (std::size_t i = 0; i < std::min(n, kHeaderAhead); ++i) {
    __builtin_prefetch(&Postings(bow[i].word));
  }
  for (std::size_t i = 0; i < n; ++i) {
    if (i + kHeaderAhead < n) __builtin_prefetch(&Postings(bow[i + kHeaderAhead].word));
    if (i + kTailAhead < n) {
      const std::vector<Posting>& ahead = Postings(bow[i + kTailAhead].word);
      __builtin_prefetch(ahead.data() + ahead.size(), 1);
    }
    Postings(bow[i].word).push_back(Posting{entry, bow[i].value});
  }
  entries_.emplace_hint(entries_.end(), id,
                        Entry{std::move(bow), std::move(metadata), std::move(geometry)});
  next_id_ = id + 1;
}

void Database::EraseLocked(std::map<EntryId, Entry>::iterator entry) {
  const EntryId id = entry->first;
  for (const BowEntry& word : entry->second.bow) {
    std::vector<Posting>& postings = Postings(word.word);
    auto it = std::lower_bound(postings.begin(), postings.end(), id,
                               [](const Posting& p, EntryId value) { return p.entry < value; });
    if (it != postings.end() && it->entry == id) postings.erase(it);
    if (postings.empty()) postings.shrink_to_fit();
  }
  entries_.erase(entry);
}

void Database::MutationListener::CommitDeferred(std::uint64_t ticket,
                                                std::function<void(std::exception_ptr)> done) {
  std::exception_ptr failure;
  try {
    Commit(ticket);
  } catch (...) {
    failure = std::current_exception();
  }
  done(failure);
}

std::uint64_t Database::ApplyAdd(BowVector bow, EntryMetadata metadata, std::string geometry,
                                 EntryId* id, MutationListener** listener) {
  ValidateBow(bow);
  std::unique_lock write(write_mutex_);
  // Only mutations change next_id_, and they are held off: reading it without
  // the shared lock is safe here.
  *id = next_id_;
  if (*id > kMaxEntryId) {
    throw Error(ErrorCode::kResourceExhausted,
                "database: entry ids are exhausted (" + std::to_string(kMaxEntryId) + ")");
  }
  std::uint64_t ticket = 0;
  *listener = listener_;
  if (*listener != nullptr) ticket = (*listener)->OnAdd(*id, bow, metadata, geometry);
  std::unique_lock lock(mutex_);
  InsertLocked(*id, std::move(bow), std::move(metadata), std::move(geometry));
  return ticket;
}

std::uint64_t Database::ApplyErase(EntryId id, MutationListener** listener) {
  std::unique_lock write(write_mutex_);
  const auto entry = entries_.find(id);
  if (entry == entries_.end()) {
    throw Error(ErrorCode::kNotFound, "entry " + std::to_string(id) + " does not exist");
  }
  std::uint64_t ticket = 0;
  *listener = listener_;
  if (*listener != nullptr) ticket = (*listener)->OnErase(id);
  std::unique_lock lock(mutex_);
  EraseLocked(entry);
  return ticket;
}

EntryId Database::Add(BowVector bow, EntryMetadata metadata, std::string geometry) {
  EntryId id = 0;
  MutationListener* listener = nullptr;
  const std::uint64_t ticket =
      ApplyAdd(std::move(bow), std::move(metadata), std::move(geometry), &id, &listener);
  if (listener != nullptr) listener->Commit(ticket);
  return id;
}

void Database::Erase(EntryId id) {
  MutationListener* listener = nullptr;
  const std::uint64_t ticket = ApplyErase(id, &listener);
  if (listener != nullptr) listener->Commit(ticket);
}

void Database::CommitLater(MutationListener* listener, std::uint64_t ticket, EntryId id,
                           CommitCallback committed) {
  if (listener == nullptr) {
    committed(id, nullptr);
    return;
  }
  listener->CommitDeferred(ticket, [id, committed = std::move(committed)](
                                       std::exception_ptr failure) { committed(id, failure); });
}

EntryId Database::AddDeferred(BowVector bow, EntryMetadata metadata, std::string geometry,
                              CommitCallback committed) {
  EntryId id = 0;
  MutationListener* listener = nullptr;
  const std::uint64_t ticket =
      ApplyAdd(std::move(bow), std::move(metadata), std::move(geometry), &id, &listener);
  CommitLater(listener, ticket, id, std::move(committed));
  return id;
}

void Database::EraseDeferred(EntryId id, CommitCallback committed) {
  MutationListener* listener = nullptr;
  const std::uint64_t ticket = ApplyErase(id, &listener);
  CommitLater(listener, ticket, id, std::move(committed));
}

bool Database::RestoreAdd(EntryId id, BowVector bow, EntryMetadata metadata, std::string geometry) {
  ValidateBow(bow);
  if (id > kMaxEntryId) {
    throw Error(ErrorCode::kInvalidArgument, "entry id " + std::to_string(id) + " out of range");
  }
  std::unique_lock write(write_mutex_);
  std::unique_lock lock(mutex_);
  if (id < next_id_) return false;
  InsertLocked(id, std::move(bow), std::move(metadata), std::move(geometry));
  return true;
}

bool Database::RestoreErase(EntryId id) {
  std::unique_lock write(write_mutex_);
  std::unique_lock lock(mutex_);
  const auto entry = entries_.find(id);
  if (entry == entries_.end()) return false;
  EraseLocked(entry);
  return true;
}

std::optional<std::string> Database::Geometry(EntryId id) const {
  std::shared_lock lock(mutex_);
  const auto entry = entries_.find(id);
  if (entry == entries_.end()) return std::nullopt;
  return entry->second.geometry;
}

namespace {

// The per-word term of hbrb::Score for the types whose score is a sum over the
// common words, and the final step applied to that sum. Accumulating the terms
// of one entry in increasing word order gives Score's result bit for bit (the
// tests compare the two).
template <ScoringType kType>
double Term(double v, double w) {
  if constexpr (kType == ScoringType::kL1) {
    return std::fabs(v - w) - std::fabs(v) - std::fabs(w);
  } else if constexpr (kType == ScoringType::kL2 || kType == ScoringType::kDotProduct) {
    return v * w;
  } else if constexpr (kType == ScoringType::kChiSquare) {
    return v + w != 0.0 ? v * w / (v + w) : 0.0;
  } else if constexpr (kType == ScoringType::kBhattacharyya) {
    return std::sqrt(v * w);
  } else {
    return 0;  // KL is not a sum over common words: only the counts are kept.
  }
}

double Finish(ScoringType type, double sum) {
  switch (type) {
    case ScoringType::kL1:
      return -sum / 2.0;
    case ScoringType::kL2:
      return sum >= 1 ? 1.0 : 1.0 - std::sqrt(1.0 - sum);
    case ScoringType::kChiSquare:
      return 2.0 * sum;
    default:
      return sum;
  }
}

// Per-entry sums of one block of entry ids.
struct Accumulator {
  double sum = 0;
  std::uint32_t common = 0;
};

// Entries are scored a block of ids at a time so that the accumulators the
// posting lists scatter into stay in the L2 cache (16 bytes x 8192).
constexpr EntryId kBlock = 8192;

// One query word: its value and the part of its posting list not walked yet.
template <typename Posting>
struct ListCursor {
  double value;
  const Posting* next;
  const Posting* end;
};

// Walks every list up to `block_end`, adding to the accumulators of the block
// starting at `base`, in list (= increasing word) order.
template <ScoringType kType, typename Posting>
void AccumulateBlock(std::vector<ListCursor<Posting>>& lists, EntryId base, EntryId block_end,
                     Accumulator* accumulators) {
  constexpr std::size_t kAhead = 4;  // Lists whose next postings are fetched ahead.
  for (std::size_t i = 0; i < lists.size(); ++i) {
    if (i + kAhead < lists.size() && lists[i + kAhead].next != lists[i + kAhead].end) {
      __builtin_prefetch(lists[i + kAhead].next);
    }
    ListCursor<Posting>& list = lists[i];
    const Posting* p = list.next;
    const double v = list.value;
    for (; p != list.end && p->entry < block_end; ++p) {
      Accumulator& a = accumulators[p->entry - base];
      ++a.common;
      if constexpr (kType != ScoringType::kKL) a.sum += Term<kType>(v, p->value);
    }
    list.next = p;
  }
}

}  // namespace

std::vector<DatabaseQueryResult> Database::Query(const BowVector& query,
                                                 const DatabaseQueryOptions& options) const {
  ValidateBow(query);
  std::shared_lock lock(mutex_);
  if (options.max_results == 0 || entries_.empty()) return {};
  const EntryId limit =
      options.max_id.has_value() ? std::min<EntryId>(*options.max_id, next_id_) : next_id_;
  std::vector<ListCursor<Posting>> lists;
  lists.reserve(query.size());
  for (const BowEntry& word : query) {
    const std::vector<Posting>* postings = FindPostings(word.word);
    if (postings == nullptr || postings->empty()) continue;
    lists.push_back({word.value, postings->data(), postings->data() + postings->size()});
  }

  // The best max_results so far, worst on top.
  const bool lower_is_better = scoring_ == ScoringType::kKL;
  auto better = [lower_is_better](const DatabaseQueryResult& a, const DatabaseQueryResult& b) {
    if (a.score != b.score) return lower_is_better ? a.score < b.score : a.score > b.score;
    return a.entry < b.entry;
  };
  std::vector<DatabaseQueryResult> best;
  best.reserve(options.max_results + 1);
  auto offer = [&](DatabaseQueryResult candidate) {
    if (best.size() == options.max_results && !better(candidate, best.front())) return;
    best.push_back(std::move(candidate));
    std::push_heap(best.begin(), best.end(), better);
    if (best.size() > options.max_results) {
      std::pop_heap(best.begin(), best.end(), better);
      best.pop_back();
    }
  };

  std::vector<Accumulator> accumulators(kBlock);
  while (true) {
    // The next block holding an unwalked posting below the limit.
    EntryId lowest = limit;
    for (const ListCursor<Posting>& list : lists) {
      if (list.next != list.end) lowest = std::min<EntryId>(lowest, list.next->entry);
    }
    if (lowest >= limit) break;
    const EntryId base = lowest / kBlock * kBlock;
    const EntryId block_end = std::min(limit, base + kBlock);
    switch (scoring_) {
      case ScoringType::kL1:
        AccumulateBlock<ScoringType::kL1>(lists, base, block_end, accumulators.data());
        break;
      case ScoringType::kL2:
        AccumulateBlock<ScoringType::kL2>(lists, base, block_end, accumulators.data());
        break;
      case ScoringType::kChiSquare:
        AccumulateBlock<ScoringType::kChiSquare>(lists, base, block_end, accumulators.data());
        break;
      case ScoringType::kKL:
        AccumulateBlock<ScoringType::kKL>(lists, base, block_end, accumulators.data());
        break;
      case ScoringType::kBhattacharyya:
        AccumulateBlock<ScoringType::kBhattacharyya>(lists, base, block_end, accumulators.data());
        break;
      case ScoringType::kDotProduct:
        AccumulateBlock<ScoringType::kDotProduct>(lists, base, block_end, accumulators.data());
        break;
    }
    for (EntryId id = base; id < block_end; ++id) {
      Accumulator& a = accumulators[id - base];
      if (a.common == 0) continue;
      double score;
      if (lower_is_better) {
        score = Score(query, entries_.find(id)->second.bow, scoring_);
      } else {
        score = Finish(scoring_, a.sum);
      }
      if (lower_is_better || score >= options.min_score) {
        offer(DatabaseQueryResult{id, score, a.common, {}});
      }
      a = Accumulator();
    }
  }
  std::sort_heap(best.begin(), best.end(), better);
  for (DatabaseQueryResult& result : best)
    result.metadata = entries_.find(result.entry)->second.metadata;
  return best;
}

std::size_t Database::size() const {
  std::shared_lock lock(mutex_);
  return entries_.size();
}

EntryId Database::next_id() const {
  std::shared_lock lock(mutex_);
  return next_id_;
}

bool Database::Contains(EntryId id) const {
  std::shared_lock lock(mutex_);
  return entries_.count(id) != 0;
}

void Database::SetMutationListener(MutationListener* listener) {
  std::unique_lock write(write_mutex_);
  listener_ = listener;
}

std::vector<std::uint8_t> Database::Serialize() const {
  std::shared_lock lock(mutex_);
  return SerializeLocked();
}

void Database::Checkpoint(
    const std::function<void(const std::vector<std::uint8_t>&)>& persist) const {
  std::unique_lock write(write_mutex_);
  std::vector<std::uint8_t> snapshot;
  {
    std::shared_lock lock(mutex_);
    snapshot = SerializeLocked();
  }
  persist(snapshot);
}

std::vector<std::uint8_t> Database::SerializeLocked() const {
  ByteWriter w;
  w.Bytes(kSnapshotMagic, sizeof(kSnapshotMagic));
  w.U32(kSnapshotVersion);
  w.U32(vocabulary_checksum_);
  w.I32(static_cast<std::int32_t>(scoring_));
  w.U64(next_id_);
  w.U64(entries_.size());
  for (const auto& [id, entry] : entries_) {
    w.U64(id);
    w.F64(entry.metadata.timestamp);
    w.SizedString(entry.metadata.data);
    w.U32(static_cast<std::uint32_t>(entry.bow.size()));
    for (const BowEntry& word : entry.bow) {
      w.U32(word.word);
      w.F64(word.value);
    }
    w.SizedString(entry.geometry);
  }
  w.U32(Crc32c(w.bytes().data(), w.size()));
  return w.Take();
}

std::unique_ptr<Database> Database::Deserialize(const std::uint8_t* data, std::size_t size,
                                                const std::string& source) {
  ByteReader r(data, size, source);
  if (std::memcmp(r.Bytes(sizeof(kSnapshotMagic), "magic"), kSnapshotMagic,
                  sizeof(kSnapshotMagic)) != 0) {
    throw Error(ErrorCode::kCorrupt, source + ": not a place database snapshot (wrong magic)");
  }
  const auto version = r.U32("version");
  if (version < 1 || version > kSnapshotVersion) {
    r.Fail("unsupported version " + std::to_string(version));
  }
  r.Require(4, "checksum");
  const auto stored_crc = LoadLittleEndian<std::uint32_t>(data + size - 4);
  const std::uint32_t crc = version >= 3 ? Crc32c(data, size - 4)
                                         : static_cast<std::uint32_t>(crc32_z(0L, data, size - 4));
  if (crc != stored_crc) throw Error(ErrorCode::kCorrupt, source + ": checksum mismatch");
  ByteReader body(data, size - 4, source);
  body.Skip(sizeof(kSnapshotMagic) + 4, "header");
  const auto checksum = body.U32("vocabulary checksum");
  const auto scoring = body.I32("scoring");
  if (scoring < 0 || scoring > static_cast<int>(ScoringType::kDotProduct)) {
    body.Fail("invalid scoring type " + std::to_string(scoring));
  }
  auto db = std::make_unique<Database>(checksum, static_cast<ScoringType>(scoring));
  const auto next_id = body.U64("next id");
  if (next_id > kMaxEntryId + 1) body.Fail("next id " + std::to_string(next_id) + " out of range");
  const auto count = body.U64("entry count");
  if (count > next_id) body.Fail("more entries than ids");
  EntryId previous = 0;
  for (std::uint64_t i = 0; i < count; ++i) {
    const auto id = body.U64("entry id");
    if (id >= next_id || (i > 0 && id <= previous)) body.Fail("entry ids out of order");
    previous = id;
    EntryMetadata metadata;
    metadata.timestamp = body.F64("timestamp");
    metadata.data = body.SizedString("metadata");
    const auto words = body.U32("word count");
    if (static_cast<std::uint64_t>(words) * 12 > size) body.Fail("word count too large");
    BowVector bow(words);
    for (auto& word : bow) {
      word.word = body.U32("word id");
      word.value = body.F64("word value");
    }
    try {
      ValidateBow(bow);
    } catch (const Error& e) {
      body.Fail(e.what());
    }
    std::string geometry;
    if (version >= 2) {
      geometry = body.SizedString("geometry");
    }
    db->InsertLocked(id, std::move(bow), std::move(metadata), std::move(geometry));
  }
  db->next_id_ = next_id;
  if (body.offset() != size - 4) body.Fail("trailing bytes");
  return db;
}

}  // namespace hbrb
