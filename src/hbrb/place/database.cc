#include "hbrb/place/database.h"

#include <zlib.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <mutex>

#include "hbrb/core/scoring.h"
#include "hbrb/util/error.h"

namespace hbrb {
namespace {

constexpr char kSnapshotMagic[8] = {'H', 'B', 'R', 'B', 'P', 'D', 'B', '\0'};
// Version 2 added the per-entry geometry bytes; version 1 is still read.
constexpr std::uint32_t kSnapshotVersion = 2;

void ValidateBow(const BowVector& bow) {
  for (std::size_t i = 0; i < bow.size(); ++i) {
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

class Writer {
 public:
  template <typename T>
  void Put(T value) {
    const auto* bytes = reinterpret_cast<const std::uint8_t*>(&value);
    out_.insert(out_.end(), bytes, bytes + sizeof(T));
  }
  void PutBytes(const void* data, std::size_t size) {
    const auto* bytes = static_cast<const std::uint8_t*>(data);
    out_.insert(out_.end(), bytes, bytes + size);
  }
  std::vector<std::uint8_t>& bytes() { return out_; }

 private:
  std::vector<std::uint8_t> out_;
};

class Reader {
 public:
  Reader(const std::uint8_t* data, std::size_t size, const std::string& source)
      : data_(data), size_(size), source_(source) {}
  template <typename T>
  T Get(const char* field) {
    T value;
    std::memcpy(&value, Take(sizeof(T), field), sizeof(T));
    return value;
  }
  const std::uint8_t* Take(std::size_t n, const char* field) {
    if (n > size_ - offset_) {
      throw Error(ErrorCode::kCorrupt, source_ + ": truncated at offset " +
                                           std::to_string(offset_) + " reading " + field);
    }
    const std::uint8_t* p = data_ + offset_;
    offset_ += n;
    return p;
  }
  std::size_t offset() const { return offset_; }
  [[noreturn]] void Fail(const std::string& what) const {
    throw Error(ErrorCode::kCorrupt, source_ + ": offset " + std::to_string(offset_) + ": " + what);
  }

 private:
  const std::uint8_t* data_;
  std::size_t size_;
  std::size_t offset_ = 0;
  const std::string& source_;
};

}  // namespace

Database::Database(std::uint32_t vocabulary_checksum, ScoringType scoring)
    : vocabulary_checksum_(vocabulary_checksum), scoring_(scoring) {}

void Database::InsertLocked(EntryId id, BowVector bow, EntryMetadata metadata,
                            std::string geometry) {
  if (!bow.empty() && bow.back().word >= inverted_.size()) inverted_.resize(bow.back().word + 1);
  const auto entry = static_cast<std::uint32_t>(id);
  // Each word touches two cold places, its list's header and its list's end:
  // both are fetched a few words ahead.
  constexpr std::size_t kHeaderAhead = 16;
  constexpr std::size_t kTailAhead = 8;
  const std::size_t n = bow.size();
  for (std::size_t i = 0; i < std::min(n, kHeaderAhead); ++i) {
    __builtin_prefetch(&inverted_[bow[i].word]);
  }
  for (std::size_t i = 0; i < n; ++i) {
    if (i + kHeaderAhead < n) __builtin_prefetch(&inverted_[bow[i + kHeaderAhead].word]);
    if (i + kTailAhead < n) {
      const std::vector<Posting>& ahead = inverted_[bow[i + kTailAhead].word];
      __builtin_prefetch(ahead.data() + ahead.size(), 1);
    }
    inverted_[bow[i].word].push_back(Posting{entry, bow[i].value});
  }
  entries_.emplace_hint(entries_.end(), id,
                        Entry{std::move(bow), std::move(metadata), std::move(geometry)});
  next_id_ = id + 1;
}

void Database::EraseLocked(std::map<EntryId, Entry>::iterator entry) {
  const EntryId id = entry->first;
  for (const BowEntry& word : entry->second.bow) {
    auto& postings = inverted_[word.word];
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
    if (word.word >= inverted_.size() || inverted_[word.word].empty()) continue;
    const std::vector<Posting>& postings = inverted_[word.word];
    lists.push_back({word.value, postings.data(), postings.data() + postings.size()});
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
  Writer w;
  w.PutBytes(kSnapshotMagic, sizeof(kSnapshotMagic));
  w.Put<std::uint32_t>(kSnapshotVersion);
  w.Put<std::uint32_t>(vocabulary_checksum_);
  w.Put<std::int32_t>(static_cast<std::int32_t>(scoring_));
  w.Put<std::uint64_t>(next_id_);
  w.Put<std::uint64_t>(entries_.size());
  for (const auto& [id, entry] : entries_) {
    w.Put<std::uint64_t>(id);
    w.Put<double>(entry.metadata.timestamp);
    w.Put<std::uint32_t>(static_cast<std::uint32_t>(entry.metadata.data.size()));
    w.PutBytes(entry.metadata.data.data(), entry.metadata.data.size());
    w.Put<std::uint32_t>(static_cast<std::uint32_t>(entry.bow.size()));
    for (const BowEntry& word : entry.bow) {
      w.Put<std::uint32_t>(word.word);
      w.Put<double>(word.value);
    }
    w.Put<std::uint32_t>(static_cast<std::uint32_t>(entry.geometry.size()));
    w.PutBytes(entry.geometry.data(), entry.geometry.size());
  }
  const auto crc = static_cast<std::uint32_t>(crc32_z(0L, w.bytes().data(), w.bytes().size()));
  w.Put<std::uint32_t>(crc);
  return std::move(w.bytes());
}

std::unique_ptr<Database> Database::Deserialize(const std::uint8_t* data, std::size_t size,
                                                const std::string& source) {
  Reader r(data, size, source);
  if (std::memcmp(r.Take(sizeof(kSnapshotMagic), "magic"), kSnapshotMagic,
                  sizeof(kSnapshotMagic)) != 0) {
    throw Error(ErrorCode::kCorrupt, source + ": not a place database snapshot (wrong magic)");
  }
  const auto version = r.Get<std::uint32_t>("version");
  if (version != 1 && version != kSnapshotVersion) {
    r.Fail("unsupported version " + std::to_string(version));
  }
  if (size < 4) r.Fail("truncated");
  std::uint32_t stored_crc;
  std::memcpy(&stored_crc, data + size - 4, 4);
  if (static_cast<std::uint32_t>(crc32_z(0L, data, size - 4)) != stored_crc) {
    throw Error(ErrorCode::kCorrupt, source + ": checksum mismatch");
  }
  Reader body(data, size - 4, source);
  body.Take(sizeof(kSnapshotMagic) + 4, "header");
  const auto checksum = body.Get<std::uint32_t>("vocabulary checksum");
  const auto scoring = body.Get<std::int32_t>("scoring");
  if (scoring < 0 || scoring > static_cast<int>(ScoringType::kDotProduct)) {
    body.Fail("invalid scoring type " + std::to_string(scoring));
  }
  auto db = std::make_unique<Database>(checksum, static_cast<ScoringType>(scoring));
  const auto next_id = body.Get<std::uint64_t>("next id");
  if (next_id > kMaxEntryId + 1) body.Fail("next id " + std::to_string(next_id) + " out of range");
  const auto count = body.Get<std::uint64_t>("entry count");
  if (count > next_id) body.Fail("more entries than ids");
  EntryId previous = 0;
  for (std::uint64_t i = 0; i < count; ++i) {
    const auto id = body.Get<std::uint64_t>("entry id");
    if (id >= next_id || (i > 0 && id <= previous)) body.Fail("entry ids out of order");
    previous = id;
    EntryMetadata metadata;
    metadata.timestamp = body.Get<double>("timestamp");
    const auto data_size = body.Get<std::uint32_t>("metadata size");
    const std::uint8_t* bytes = body.Take(data_size, "metadata");
    metadata.data.assign(reinterpret_cast<const char*>(bytes), data_size);
    const auto words = body.Get<std::uint32_t>("word count");
    if (static_cast<std::uint64_t>(words) * 12 > size) body.Fail("word count too large");
    BowVector bow(words);
    for (auto& word : bow) {
      word.word = body.Get<std::uint32_t>("word id");
      word.value = body.Get<double>("word value");
    }
    try {
      ValidateBow(bow);
    } catch (const Error& e) {
      body.Fail(e.what());
    }
    std::string geometry;
    if (version >= 2) {
      const auto geometry_size = body.Get<std::uint32_t>("geometry size");
      const std::uint8_t* geometry_bytes = body.Take(geometry_size, "geometry");
      geometry.assign(reinterpret_cast<const char*>(geometry_bytes), geometry_size);
    }
    db->InsertLocked(id, std::move(bow), std::move(metadata), std::move(geometry));
  }
  db->next_id_ = next_id;
  if (body.offset() != size - 4) body.Fail("trailing bytes");
  return db;
}

}  // namespace hbrb
