#include "hbrb/place/place_index.h"

#include <zlib.h>

#include <algorithm>
#include <bit>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <functional>
#include <limits>
#include <mutex>
#include <new>
#include <utility>

#include "hbrb/core/scoring.h"
#include "hbrb/util/bytes.h"
#include "hbrb/util/crc32c.h"
#include "hbrb/util/error.h"
#include "hbrb/util/limits.h"

namespace hbrb {

void ValidateBow(const BowVector& bow, std::uint32_t words) {
  for (std::size_t i = 0; i < bow.size(); ++i) {
    if (bow[i].word >= words) {
      throw Error(ErrorCode::kInvalidArgument,
                  "bow vector entry " + std::to_string(i) + ": word id " +
                      std::to_string(bow[i].word) + " beyond the " + std::to_string(words) +
                      (words == kMaxWords ? " words of the largest vocabulary"
                                          : " words of the vocabulary"));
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

std::uint32_t WordLimit(const std::optional<VocabularyWords>& vocabulary, std::uint32_t checksum) {
  if (!vocabulary || vocabulary->checksum != checksum) return kMaxWords;
  return std::min(vocabulary->words, kMaxWords);
}

namespace {

// ---- Weight codes ----------------------------------------------------------
// A weight w in [2^-27, 32) is coded as 16 bits, exponent e (5 bits) and
// mantissa m (11 bits): (1 + m / 2048) * 2^(e - 27), rounded to nearest, so
// that |w - decoded| <= 2^-12 * decoded. Code 0 is 0 exactly (either sign).
// kNoCode stands for every other value (negative, tiny, huge): such an
// entry's score has no bound from the codes.
constexpr int kWeightExponentBias = 27;
constexpr std::uint16_t kNoCode = 0xFFFF;

std::uint16_t EncodeWeight(double w) {
  if (w == 0) return 0;
  std::uint64_t bits;
  std::memcpy(&bits, &w, sizeof bits);
  if (bits >> 63) return kNoCode;  // Negative (NaN never reaches here).
  int exponent = static_cast<int>(bits >> 52) - 1023;
  std::uint64_t mantissa =
      ((bits & ((std::uint64_t{1} << 52) - 1)) + (std::uint64_t{1} << 40)) >> 41;
  if (mantissa == 2048) {
    mantissa = 0;
    ++exponent;
  }
  const int field = exponent + kWeightExponentBias;
  if (field < 0 || field > 31) return kNoCode;
  const auto code = static_cast<std::uint32_t>(field) << 11 | static_cast<std::uint32_t>(mantissa);
  return code == 0 || code >= kNoCode ? kNoCode : static_cast<std::uint16_t>(code);
}

inline double DecodeWeight(std::uint16_t code) {
  const std::uint64_t bits =
      (std::uint64_t{code} << 41) + (std::uint64_t{1023 - kWeightExponentBias} << 52);
  double w;
  std::memcpy(&w, &bits, sizeof w);
  return code == 0 ? 0.0 : w;
}

// ---- Postings --------------------------------------------------------------
// A posting is 4 bytes, little-endian: its distance (16 bits) and its weight's
// code (16 bits); a distance from kLongDistance up is kLongDistance, the
// code, then the distance in 32 bits (8 bytes).
constexpr std::uint32_t kLongDistance = 0xFFFF;

inline std::size_t PostingSize(std::uint32_t distance) { return distance < kLongDistance ? 4 : 8; }

inline std::uint32_t Load32(const std::uint8_t* p) {
  std::uint32_t value;
  std::memcpy(&value, p, sizeof value);
  return value;
}

inline std::uint8_t* PutPosting(std::uint8_t* out, std::uint32_t distance, std::uint16_t code) {
  const std::uint32_t head = std::min(distance, kLongDistance) | std::uint32_t{code} << 16;
  std::memcpy(out, &head, 4);
  if (distance < kLongDistance) return out + 4;
  std::memcpy(out + 4, &distance, 4);
  return out + 8;
}

// The distance of the posting at `p`, whose first 4 bytes are `head`.
inline std::uint32_t DistanceOf(std::uint32_t head, const std::uint8_t* p) {
  const std::uint32_t distance = head & 0xFFFF;
  return distance < kLongDistance ? distance : Load32(p + 4);
}

inline std::size_t SizeOf(std::uint32_t head) { return (head & 0xFFFF) < kLongDistance ? 4 : 8; }

// Bytes allocated for a list using `bytes`: rounded up to a step of 1/16 to
// 1/8 of the size (16 at least), less the 8 bytes of the allocator's chunk
// header, so that an allocation fills its chunk.
inline std::size_t CapacityFor(std::size_t bytes) {
  if (bytes == 0) return 0;
  const std::size_t with_header = bytes + 8;
  const unsigned width = static_cast<unsigned>(std::bit_width(with_header));
  const unsigned shift = std::max(4u, width > 4 ? width - 4 : 0u);
  const std::size_t step = std::size_t{1} << shift;
  return ((with_header + step - 1) & ~(step - 1)) - 8;
}

}  // namespace

PlaceIndex::PostingList::~PostingList() { std::free(data_); }

std::size_t PlaceIndex::PostingList::capacity() const { return CapacityFor(size_); }

void PlaceIndex::PostingList::Resize(std::size_t bytes) {
  if (bytes == 0) {
    std::free(data_);
    data_ = nullptr;
    return;
  }
  auto* grown = static_cast<std::uint8_t*>(std::realloc(data_, bytes));
  if (grown == nullptr) throw std::bad_alloc();
  data_ = grown;
}

void PlaceIndex::PostingList::Append(std::uint32_t entry, std::uint16_t weight) {
  const std::uint32_t gap = empty() ? entry : entry - last_ - 1;
  const std::size_t used = std::size_t{size_} + PostingSize(gap);
  if (used > std::numeric_limits<std::uint32_t>::max()) {
    throw Error(ErrorCode::kResourceExhausted, "place index: a posting list reached 4 GiB");
  }
  if (CapacityFor(used) != CapacityFor(size_)) Resize(CapacityFor(used));
  AppendReserved(entry, weight);
}

void PlaceIndex::PostingList::Reserve(std::size_t bytes) {
  const std::size_t needed = std::size_t{size_} + bytes;
  if (needed > std::numeric_limits<std::uint32_t>::max()) {
    throw Error(ErrorCode::kResourceExhausted, "place index: a posting list reached 4 GiB");
  }
  if (CapacityFor(needed) != CapacityFor(size_)) Resize(CapacityFor(needed));
}

void PlaceIndex::PostingList::AppendReserved(std::uint32_t entry, std::uint16_t weight) {
  std::uint8_t* out = PutPosting(data_ + size_, empty() ? entry : entry - last_ - 1, weight);
  size_ = static_cast<std::uint32_t>(out - data_);
  last_ = entry;
}

bool PlaceIndex::PostingList::Remove(std::uint32_t entry) {
  std::uint8_t* const end = data_ + size_;
  std::int64_t previous = -1;
  for (std::uint8_t* p = data_; p < end;) {
    const std::uint32_t head = Load32(p);
    const std::uint32_t gap = DistanceOf(head, p);
    const std::int64_t id = previous + 1 + gap;
    if (id > entry) return false;
    std::uint8_t* const next = p + SizeOf(head);
    if (id < entry) {
      previous = id;
      p = next;
      continue;
    }
    std::size_t new_size;
    if (next == end) {
      new_size = static_cast<std::size_t>(p - data_);
      if (previous >= 0) last_ = static_cast<std::uint32_t>(previous);
    } else {
      // The next posting's distance now runs from `previous`; it never takes
      // more bytes than the two postings it replaces.
      const std::uint32_t next_head = Load32(next);
      const std::uint32_t next_gap = DistanceOf(next_head, next);
      std::uint8_t* const after = next + SizeOf(next_head);
      std::uint8_t merged[8];
      const std::size_t merged_size = static_cast<std::size_t>(
          PutPosting(merged, gap + 1 + next_gap, static_cast<std::uint16_t>(next_head >> 16)) -
          merged);
      std::memcpy(p, merged, merged_size);
      std::memmove(p + merged_size, after, static_cast<std::size_t>(end - after));
      new_size = size_ - static_cast<std::size_t>(after - p) + merged_size;
    }
    const std::size_t old_capacity = CapacityFor(size_);
    size_ = static_cast<std::uint32_t>(new_size);
    if (CapacityFor(size_) != old_capacity) Resize(CapacityFor(size_));
    return true;
  }
  return false;
}

PlaceIndex::PlaceIndex(std::uint32_t vocabulary_checksum, ScoringType scoring)
    : vocabulary_checksum_(vocabulary_checksum), scoring_(scoring) {}

PlaceIndex::PostingList& PlaceIndex::Postings(WordId word) {
  const std::size_t chunk = word >> kChunkBits;
  if (chunk >= inverted_.size()) inverted_.resize(chunk + 1);
  if (!inverted_[chunk]) inverted_[chunk] = std::make_unique<PostingChunk>();
  return (*inverted_[chunk])[word & (kWordsPerChunk - 1)];
}

const PlaceIndex::PostingList* PlaceIndex::FindPostings(WordId word) const {
  const std::size_t chunk = word >> kChunkBits;
  if (chunk >= inverted_.size() || !inverted_[chunk]) return nullptr;
  return &(*inverted_[chunk])[word & (kWordsPerChunk - 1)];
}

namespace {

[[noreturn]] void ThrowOutOfOrder(EntryId id, EntryId next_id) {
  throw Error(ErrorCode::kInvalidArgument, "place index: entry id " + std::to_string(id) +
                                               " out of order (next id " + std::to_string(next_id) +
                                               ")");
}

}  // namespace

namespace {

bool HasWeightWithoutCode(const BowVector& bow) {
  return std::any_of(bow.begin(), bow.end(),
                     [](const BowEntry& word) { return EncodeWeight(word.value) == kNoCode; });
}

}  // namespace

void PlaceIndex::NoteUnboundedLocked(EntryId id, const BowVector& bow) {
  if (HasWeightWithoutCode(bow)) unbounded_entries_.push_back(static_cast<std::uint32_t>(id));
}

void PlaceIndex::Insert(EntryId id, PlaceEntryPtr entry) {
  std::unique_lock lock(mutex_);
  if (id < next_id_ || id > kMaxEntryId) ThrowOutOfOrder(id, next_id_);
  // Room made first: nothing throws once the entry is indexed.
  const bool unbounded = HasWeightWithoutCode(entry->bow);
  if (unbounded) unbounded_entries_.reserve(unbounded_entries_.size() + 1);
  InsertLocked(id, entry);
  if (unbounded) unbounded_entries_.push_back(static_cast<std::uint32_t>(id));
  entries_.emplace_hint(entries_.end(), id, std::move(entry));
  next_id_ = id + 1;
}

void PlaceIndex::InsertBatch(std::vector<std::pair<EntryId, PlaceEntryPtr>> entries) {
  std::unique_lock lock(mutex_);
  EntryId next = next_id_;
  WordId largest_word = 0;
  for (const auto& [id, entry] : entries) {
    if (id < next || id > kMaxEntryId) ThrowOutOfOrder(id, next);
    next = id + 1;
    if (!entry->bow.empty()) largest_word = std::max(largest_word, entry->bow.back().word);
  }
  // Not worth a pass over every word for a few entries (a log's adds between
  // erases): those lists grow as adds grow them.
  constexpr std::size_t kSizedBatch = 256;
  if (entries.size() < kSizedBatch) {
    for (auto& [id, entry] : entries) InsertLocked(id, entry);
  } else {
    // Each list (and chunk) sized once for the bytes the batch adds to it.
    std::vector<std::uint32_t> added(std::size_t{largest_word} + 1, 0);
    std::vector<std::uint32_t> last(std::size_t{largest_word} + 1, 0);
    for (const auto& [id, entry] : entries) {
      const auto posting_id = static_cast<std::uint32_t>(id);
      for (const BowEntry& word : entry->bow) {
        std::uint32_t gap = posting_id;
        if (added[word.word] != 0) {
          gap = posting_id - last[word.word] - 1;
        } else {
          const PostingList* list = FindPostings(word.word);
          if (list != nullptr && !list->empty()) gap = posting_id - list->last() - 1;
        }
        added[word.word] += static_cast<std::uint32_t>(PostingSize(gap));
        last[word.word] = posting_id;
      }
    }
    for (std::size_t word = 0; word < added.size(); ++word) {
      if (added[word] != 0) Postings(static_cast<WordId>(word)).Reserve(added[word]);
    }
    InsertStagedLocked(entries);
  }
  for (auto& [id, entry] : entries) {
    NoteUnboundedLocked(id, entry->bow);
    entries_.emplace_hint(entries_.end(), id, std::move(entry));
  }
  next_id_ = next;
}

void PlaceIndex::InsertStagedLocked(const std::vector<std::pair<EntryId, PlaceEntryPtr>>& entries) {
  // Entry by entry, every word lands in another list: a cache miss for its
  // header and one for its end, whatever the prefetching. Staged a group of
  // entries at a time by chunk of kWordsPerChunk lists (a stable counting
  // sort, so that each list still gets its entries by increasing id), the
  // postings of one chunk land in lists whose headers and ends stay cached.
  struct Staged {
    std::uint32_t word;
    std::uint32_t entry;
    std::uint16_t code;
  };
  constexpr std::size_t kGroupEntries = 4096;
  std::vector<std::size_t> chunk_start;
  std::vector<Staged> staged;
  for (std::size_t group = 0; group < entries.size(); group += kGroupEntries) {
    const std::size_t group_end = std::min(entries.size(), group + kGroupEntries);
    chunk_start.assign(inverted_.size() + 1, 0);
    std::size_t total = 0;
    for (std::size_t i = group; i < group_end; ++i) {
      for (const BowEntry& word : entries[i].second->bow)
        ++chunk_start[(word.word >> kChunkBits) + 1];
      total += entries[i].second->bow.size();
    }
    for (std::size_t chunk = 1; chunk < chunk_start.size(); ++chunk) {
      chunk_start[chunk] += chunk_start[chunk - 1];
    }
    staged.resize(total);
    std::vector<std::size_t> fill(chunk_start.begin(), chunk_start.end() - 1);
    for (std::size_t i = group; i < group_end; ++i) {
      const auto posting_id = static_cast<std::uint32_t>(entries[i].first);
      for (const BowEntry& word : entries[i].second->bow) {
        staged[fill[word.word >> kChunkBits]++] =
            Staged{word.word, posting_id, EncodeWeight(word.value)};
      }
    }
    for (std::size_t chunk = 0; chunk + 1 < chunk_start.size(); ++chunk) {
      if (chunk_start[chunk] == chunk_start[chunk + 1]) continue;
      PostingChunk& lists = *inverted_[chunk];
      for (std::size_t k = chunk_start[chunk]; k < chunk_start[chunk + 1]; ++k) {
        lists[staged[k].word & (kWordsPerChunk - 1)].AppendReserved(staged[k].entry,
                                                                    staged[k].code);
      }
    }
  }
}

void PlaceIndex::InsertLocked(EntryId id, const PlaceEntryPtr& entry) {
  const auto posting_id = static_cast<std::uint32_t>(id);
  const BowVector& bow = entry->bow;
  // Each word touches two cold places, its list's header and its list's end:
  // both are fetched a few words ahead.
  constexpr std::size_t kHeaderAhead = 16;
  constexpr std::size_t kTailAhead = 8;
  const std::size_t n = bow.size();
  for (std::size_t i = 0; i < std::min(n, kHeaderAhead); ++i) {
    __builtin_prefetch(&Postings(bow[i].word));
  }
  std::size_t i = 0;
  try {
    for (; i < n; ++i) {
      if (i + kHeaderAhead < n) __builtin_prefetch(&Postings(bow[i + kHeaderAhead].word));
      if (i + kTailAhead < n) {
        const PostingList& ahead = Postings(bow[i + kTailAhead].word);
        __builtin_prefetch(ahead.data() + ahead.size(), 1);
      }
      Postings(bow[i].word).Append(posting_id, EncodeWeight(bow[i].value));
    }
  } catch (...) {
    // The words indexed so far are taken out again: the entry is not indexed.
    for (std::size_t j = 0; j < i; ++j) Postings(bow[j].word).Remove(posting_id);
    throw;
  }
}

bool PlaceIndex::Erase(EntryId id) {
  std::unique_lock lock(mutex_);
  const auto entry = entries_.find(id);
  if (entry == entries_.end()) return false;
  const auto posting_id = static_cast<std::uint32_t>(id);
  for (const BowEntry& word : entry->second->bow) Postings(word.word).Remove(posting_id);
  const auto unbounded =
      std::lower_bound(unbounded_entries_.begin(), unbounded_entries_.end(), posting_id);
  if (unbounded != unbounded_entries_.end() && *unbounded == posting_id) {
    unbounded_entries_.erase(unbounded);
  }
  entries_.erase(entry);
  return true;
}

void PlaceIndex::AdvanceNextId(EntryId next_id) {
  std::unique_lock lock(mutex_);
  next_id_ = std::max(next_id_, next_id);
}

PlaceEntryPtr PlaceIndex::Find(EntryId id) const {
  std::shared_lock lock(mutex_);
  const auto entry = entries_.find(id);
  return entry == entries_.end() ? nullptr : entry->second;
}

std::vector<std::pair<EntryId, PlaceEntryPtr>> PlaceIndex::Range(EntryId from, EntryId end,
                                                                 std::size_t max_count) const {
  std::vector<std::pair<EntryId, PlaceEntryPtr>> found;
  found.reserve(max_count);
  std::shared_lock lock(mutex_);
  for (auto it = entries_.lower_bound(from);
       it != entries_.end() && it->first < end && found.size() < max_count; ++it) {
    found.emplace_back(it->first, it->second);
  }
  return found;
}

std::size_t PlaceIndex::size() const {
  std::shared_lock lock(mutex_);
  return entries_.size();
}

EntryId PlaceIndex::next_id() const {
  std::shared_lock lock(mutex_);
  return next_id_;
}

bool PlaceIndex::Contains(EntryId id) const {
  std::shared_lock lock(mutex_);
  return entries_.count(id) != 0;
}

std::size_t PlaceIndex::posting_bytes() const {
  std::shared_lock lock(mutex_);
  std::size_t bytes = inverted_.capacity() * sizeof(inverted_[0]) +
                      unbounded_entries_.capacity() * sizeof(std::uint32_t);
  for (const auto& chunk : inverted_) {
    if (!chunk) continue;
    bytes += sizeof(PostingChunk);
    for (const PostingList& list : *chunk) bytes += list.capacity();
  }
  return bytes;
}

namespace {

// The per-word term of hbrb::Score for the types whose score is a sum over the
// common words, and the final step applied to that sum (non-decreasing in it).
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
    return 0;
  }
}

template <ScoringType kType>
double Finish(double sum) {
  if constexpr (kType == ScoringType::kL1) {
    return -sum / 2.0;
  } else if constexpr (kType == ScoringType::kL2) {
    return sum >= 1 ? 1.0 : 1.0 - std::sqrt(1.0 - sum);
  } else if constexpr (kType == ScoringType::kChiSquare) {
    return 2.0 * sum;
  } else {
    return sum;
  }
}

// How far a term over a decoded weight d may be from the term over the exact
// weight w (|w - d| <= 2^-12 d, both >= 0), for a query value v:
//  - v >= 0, every type: at most 2^-12 (1 + 2^-11) |term over d|. All terms
//    have one sign, so a sum over decoded weights is within that factor of
//    |sum| of the exact one: no bound needs accumulating.
//  - L1, v < 0: the term is 0 over any w >= 0.
//  - L2, dot product, v < 0: v w moves |v| |w - d| <= 2^-12 |v| d, summed
//    per entry (Accumulator::bound += |v| d; terms of both signs).
//  - chi-square, Bhattacharyya, v < 0: no bound (the bound adds infinity:
//    such entries are scored from their vectors).
constexpr double kRelativeError = 0x1p-12 * (1 + 0x1p-10);  // 2^-12 (1 + 2^-11), widened.

// Per-entry sums of one block of entry ids: the sum of the terms over the
// decoded weights, what bounds its distance from the exact sum where terms
// have both signs (else 0; infinity for an entry without a bound), the words
// in common.
struct Accumulator {
  double sum = 0;
  float bound = 0;
  std::uint32_t common = 0;
};

// Entries are scored a block of ids at a time so that the accumulators the
// posting lists scatter into stay in the L2 cache (16 bytes x 16384).
constexpr EntryId kBlock = 16384;
constexpr std::uint32_t kListEnd = std::numeric_limits<std::uint32_t>::max();

// The accumulators of one block, kept by each thread between its queries (all
// zero then, every query clearing those it used): a query neither allocates
// nor clears them. A query that throws takes its accumulators with it.
class BlockAccumulators {
 public:
  BlockAccumulators() : accumulators_(std::exchange(Spare(), {})) {
    if (accumulators_.size() != kBlock) accumulators_.assign(kBlock, Accumulator());
  }
  BlockAccumulators(const BlockAccumulators&) = delete;
  BlockAccumulators& operator=(const BlockAccumulators&) = delete;
  Accumulator* data() { return accumulators_.data(); }
  Accumulator& operator[](std::size_t i) { return accumulators_[i]; }
  // Hands them back to the thread, every one cleared.
  void Release() { Spare() = std::move(accumulators_); }

 private:
  static std::vector<Accumulator>& Spare() {
    thread_local std::vector<Accumulator> spare;
    return spare;
  }
  std::vector<Accumulator> accumulators_;
};

// One query word: its value, what its postings' |terms| are multiplied by in
// the bound (1, or infinity where there is none), and the part of its
// posting list not walked yet: `entry` is the id of the next posting (kListEnd
// past the end), `head` its first 4 bytes and `last` the address of its last
// 4 bytes (its head, or its long distance), so that the posting after it
// starts at last + 4 whatever its size.
struct ListCursor {
  double value;
  double bound_scale;
  const std::uint8_t* last;
  const std::uint8_t* end;
  std::uint32_t entry;
  std::uint32_t head;
};

// A list being walked: its cursor's state in registers.
struct ListWalk {
  const std::uint8_t* last;
  const std::uint8_t* end;
  std::uint32_t entry;
  std::uint32_t head;
  double value;
  double scale;

  explicit ListWalk(const ListCursor& list)
      : last(list.last),
        end(list.end),
        entry(list.entry),
        head(list.head),
        value(list.value),
        scale(list.bound_scale) {}
  void Store(ListCursor& list) const {
    list.last = last;
    list.entry = entry;
    list.head = head;
  }
  // Adds posting `entry` to its accumulator and moves to the next posting.
  template <ScoringType kType, bool kSigned>
  void Step(EntryId base, Accumulator* accumulators) {
    Accumulator& a = accumulators[entry - base];
    ++a.common;
    if constexpr (kType != ScoringType::kKL) {
      const double term = Term<kType>(value, DecodeWeight(static_cast<std::uint16_t>(head >> 16)));
      a.sum += term;
      if constexpr (kSigned) a.bound += static_cast<float>(scale * std::fabs(term));
    }
    // The next posting's address never waits for this one's bytes: a long
    // distance (rare) takes a branch of its own, predicted not taken.
    last += 4;
    if (last == end) {
      entry = kListEnd;
      return;
    }
    head = Load32(last);
    std::uint32_t distance = head & 0xFFFF;
    if (distance == kLongDistance) [[unlikely]] {
      last += 4;
      distance = Load32(last);
    }
    entry += distance + 1;
  }
};

// Walks every list up to `block_end`, adding to the accumulators of the block
// starting at `base`; kSigned: accumulates the bound (query values of both
// signs).
template <ScoringType kType, bool kSigned>
void AccumulateBlock(std::vector<ListCursor>& lists, EntryId base, EntryId block_end,
                     Accumulator* accumulators) {
  constexpr std::size_t kAhead = 8;  // Lists whose next postings are fetched ahead.
  const std::size_t n = lists.size();
  for (std::size_t i = 0; i < n; ++i) {
    if (i + kAhead < n) __builtin_prefetch(lists[i + kAhead].last);
    if (lists[i].entry >= block_end) continue;
    ListWalk walk(lists[i]);
    do {
      walk.Step<kType, kSigned>(base, accumulators);
    } while (walk.entry < block_end);
    walk.Store(lists[i]);
  }
}

// The cursors of the query's words that have postings. Each word costs two
// cold loads, its list's header then its first posting: the headers are
// fetched a few words ahead, each list's first posting as soon as its header
// is read, and the first postings read once all are on their way.
template <typename FindList>
std::vector<ListCursor> OpenLists(const BowVector& query, ScoringType type, FindList find) {
  constexpr std::size_t kAhead = 8;
  std::vector<ListCursor> lists;
  lists.reserve(query.size());
  for (std::size_t i = 0; i < query.size(); ++i) {
    if (i + kAhead < query.size()) {
      if (const auto* ahead = find(query[i + kAhead].word)) __builtin_prefetch(ahead);
    }
    const auto* postings = find(query[i].word);
    if (postings == nullptr || postings->empty()) continue;
    __builtin_prefetch(postings->data());
    double scale = 1;
    if ((type == ScoringType::kChiSquare || type == ScoringType::kBhattacharyya) &&
        query[i].value < 0) {
      scale = std::numeric_limits<double>::infinity();
    }
    lists.push_back(
        {query[i].value, scale, postings->data(), postings->data() + postings->size(), 0, 0});
  }
  for (ListCursor& list : lists) {
    list.head = Load32(list.last);
    list.entry = DistanceOf(list.head, list.last);
    if (SizeOf(list.head) == 8) list.last += 4;
  }
  return lists;
}

// The lowest id among the lists' next postings (kListEnd when all are walked).
EntryId LowestNext(const std::vector<ListCursor>& lists) {
  EntryId lowest = kListEnd;
  for (const ListCursor& list : lists) lowest = std::min<EntryId>(lowest, list.entry);
  return lowest;
}

}  // namespace

std::vector<DatabaseQueryResult> PlaceIndex::Query(const BowVector& query,
                                                   const DatabaseQueryOptions& options) const {
  ValidateBow(query);
  std::shared_lock lock(mutex_);
  if (options.max_results == 0 || entries_.empty()) return {};
  const EntryId limit =
      options.max_id.has_value() ? std::min<EntryId>(*options.max_id, next_id_) : next_id_;
  std::vector<DatabaseQueryResult> best;
  switch (scoring_) {
    case ScoringType::kL1:
      best = QuerySum<ScoringType::kL1>(query, options, limit);
      break;
    case ScoringType::kL2:
      best = QuerySum<ScoringType::kL2>(query, options, limit);
      break;
    case ScoringType::kChiSquare:
      best = QuerySum<ScoringType::kChiSquare>(query, options, limit);
      break;
    case ScoringType::kKL:
      best = QueryDivergence(query, options, limit);
      break;
    case ScoringType::kBhattacharyya:
      best = QuerySum<ScoringType::kBhattacharyya>(query, options, limit);
      break;
    case ScoringType::kDotProduct:
      best = QuerySum<ScoringType::kDotProduct>(query, options, limit);
      break;
  }
  for (DatabaseQueryResult& result : best) {
    result.metadata = entries_.find(result.entry)->second->metadata;
  }
  return best;
}

namespace {

// The best max_results offered so far (exact scores), worst on top.
class BestResults {
 public:
  BestResults(std::size_t max_results, bool lower_is_better)
      : max_results_(max_results), lower_is_better_(lower_is_better) {
    best_.reserve(max_results + 1);
  }
  bool full() const { return best_.size() == max_results_; }
  // The worst kept; only when full().
  const DatabaseQueryResult& worst() const { return best_.front(); }
  void Offer(DatabaseQueryResult candidate) {
    if (full() && !Better(candidate, best_.front())) return;
    best_.push_back(std::move(candidate));
    std::push_heap(best_.begin(), best_.end(), Compare());
    if (best_.size() > max_results_) {
      std::pop_heap(best_.begin(), best_.end(), Compare());
      best_.pop_back();
    }
  }
  std::vector<DatabaseQueryResult> Take() {
    std::sort_heap(best_.begin(), best_.end(), Compare());
    return std::move(best_);
  }

 private:
  bool Better(const DatabaseQueryResult& a, const DatabaseQueryResult& b) const {
    if (a.score != b.score) return lower_is_better_ ? a.score < b.score : a.score > b.score;
    return a.entry < b.entry;
  }
  struct Comparison {
    const BestResults* results;
    bool operator()(const DatabaseQueryResult& a, const DatabaseQueryResult& b) const {
      return results->Better(a, b);
    }
  };
  Comparison Compare() const { return Comparison{this}; }

  std::size_t max_results_;
  bool lower_is_better_;
  std::vector<DatabaseQueryResult> best_;
};

}  // namespace

std::vector<DatabaseQueryResult> PlaceIndex::QueryDivergence(const BowVector& query,
                                                             const DatabaseQueryOptions& options,
                                                             EntryId limit) const {
  std::vector<ListCursor> lists =
      OpenLists(query, scoring_, [this](WordId word) { return FindPostings(word); });
  BestResults best(options.max_results, /*lower_is_better=*/true);
  BlockAccumulators accumulators;
  while (true) {
    const EntryId lowest = LowestNext(lists);
    if (lowest >= limit) break;
    const EntryId base = lowest / kBlock * kBlock;
    const EntryId block_end = std::min(limit, base + kBlock);
    AccumulateBlock<ScoringType::kKL, false>(lists, base, block_end, accumulators.data());
    for (EntryId id = base; id < block_end; ++id) {
      Accumulator& a = accumulators[id - base];
      if (a.common == 0) continue;
      best.Offer({id, Score(query, entries_.find(id)->second->bow, scoring_), a.common, {}});
      a = Accumulator();
    }
  }
  accumulators.Release();
  return best.Take();
}

template <ScoringType kType>
std::vector<DatabaseQueryResult> PlaceIndex::QuerySum(const BowVector& query,
                                                      const DatabaseQueryOptions& options,
                                                      EntryId limit) const {
  std::vector<ListCursor> lists =
      OpenLists(query, kType, [this](WordId word) { return FindPostings(word); });
  const std::size_t k = options.max_results;
  const double min_score = options.min_score;
  constexpr double kInfinity = std::numeric_limits<double>::infinity();
  // An L1 term rounds relative to |v| + |w|, not to its own size: the
  // query's part of that, for every candidate (the weights' part is in the
  // bound's second factor).
  const bool has_negative_values =
      kType != ScoringType::kL1 &&
      std::any_of(query.begin(), query.end(), [](const BowEntry& word) { return word.value < 0; });
  double query_slack = 0;
  if constexpr (kType == ScoringType::kL1) {
    for (const BowEntry& word : query) query_slack += std::fabs(word.value);
    query_slack *= 0x1p-46;
  }

  // Entries that may rank among the results: their score lies in [low, high].
  struct Candidate {
    std::uint32_t entry;
    std::uint32_t common;
    double low;
    double high;
  };
  std::vector<Candidate> candidates;
  // The k highest lower bounds of entries scoring at least min_score, lowest
  // on top: once k are known, an entry whose upper bound is below the top
  // cannot rank.
  std::vector<double> lows;
  lows.reserve(k + 1);
  double threshold = -kInfinity;
  auto drop_below_threshold = [&] {
    std::erase_if(candidates, [&](const Candidate& c) { return c.high < threshold; });
  };

  BlockAccumulators accumulators;
  // An entry's upper bound below `cutoff` cannot rank.
  double cutoff = min_score;
  const double fixed_slack = 4 * 0x1p-44 + query_slack;
  // The bound, widened for the rounding of both sums (at most `common` terms
  // each; relative to the terms, and for L1 to the values and to the
  // weights, below 32) and of the float sum of |terms|.
  auto bound_of = [&]<bool kSigned>(double sum, double common, double extra) {
    const double slack = common * 0x1p-44 + fixed_slack;
    const double relative = kRelativeError + (common + 4) * 0x1p-50;
    return kSigned ? extra * (1 + (common + 2) * 0x1p-23) * relative + slack
                   : std::fabs(sum) * relative + slack + extra;
  };
  // Finish decreases for L1 (a sum of non-positive terms).
  constexpr bool kDecreasing = kType == ScoringType::kL1;
  // No entry has more words in common than the query has lists, and every
  // step of bound_of and of the upper bound over it is monotonic: the upper
  // bound over that count is at least an entry's own, so that an entry whose
  // bound over it is below the cutoff is passed over without a branch on
  // its count (a coin toss, at about one posting per entry).
  const auto most_common = static_cast<double>(lists.size());
  // Whether an entry's upper bound over that count reaches the cutoff (never
  // false for a NaN).
  auto may_rank = [&]<bool kSigned>(const Accumulator& a) {
    const double widest = bound_of.template operator()<kSigned>(a.sum, most_common, a.bound);
    return !(Finish<kType>(kDecreasing ? a.sum - widest : a.sum + widest) < cutoff);
  };
  // Entry `id` among the candidates if it may rank.
  auto offer = [&]<bool kSigned>(EntryId id, const Accumulator& a) {
    if (a.common == 0 || !may_rank.template operator()<kSigned>(a)) return;
    const double sum = a.sum;
    const double common = a.common;
    const double bound = bound_of.template operator()<kSigned>(sum, common, a.bound);
    double high = Finish<kType>(kDecreasing ? sum - bound : sum + bound);
    if (high < cutoff) return;  // Never taken for a NaN: kept below.
    double low = -kInfinity;
    if (std::isfinite(sum) && std::isfinite(bound)) {
      low = Finish<kType>(kDecreasing ? sum + bound : sum - bound);
    } else {
      high = kInfinity;
    }
    candidates.push_back(
        {static_cast<std::uint32_t>(id), static_cast<std::uint32_t>(common), low, high});
    if (low >= min_score && (lows.size() < k || low > lows.front())) {
      lows.push_back(low);
      std::push_heap(lows.begin(), lows.end(), std::greater<>());
      if (lows.size() > k) {
        std::pop_heap(lows.begin(), lows.end(), std::greater<>());
        lows.pop_back();
      }
      if (lows.size() == k) {
        threshold = lows.front();
        cutoff = std::max(threshold, min_score);
      }
    }
  };
  // The candidates of one block, its accumulators cleared. A group of
  // entries takes one branch, on whether any of them may rank: most groups
  // hold none once the cutoff is known.
  auto offer_block = [&]<bool kSigned>(EntryId base, EntryId block_end) {
    constexpr std::size_t kGroup = 8;
    const auto size = static_cast<std::size_t>(block_end - base);
    for (std::size_t i = 0; i < size; i += kGroup) {
      Accumulator* const group = accumulators.data() + i;
      const std::size_t n = std::min(kGroup, size - i);
      bool any = n < kGroup;
      if (!any) {
        for (std::size_t j = 0; j < kGroup; ++j)
          any |= may_rank.template operator()<kSigned>(group[j]);
      }
      if (any) {
        for (std::size_t j = 0; j < n; ++j)
          offer.template operator()<kSigned>(base + i + j, group[j]);
      }
      std::fill_n(group, n, Accumulator());
    }
  };
  while (true) {
    const EntryId lowest = LowestNext(lists);
    if (lowest >= limit) break;
    const EntryId base = lowest / kBlock * kBlock;
    const EntryId block_end = std::min(limit, base + kBlock);
    if (has_negative_values) {
      AccumulateBlock<kType, true>(lists, base, block_end, accumulators.data());
    } else {
      AccumulateBlock<kType, false>(lists, base, block_end, accumulators.data());
    }
    for (auto it = std::lower_bound(unbounded_entries_.begin(), unbounded_entries_.end(), base);
         it != unbounded_entries_.end() && *it < block_end; ++it) {
      Accumulator& a = accumulators[*it - base];
      if (a.common != 0) a.bound = std::numeric_limits<float>::infinity();
    }
    if (has_negative_values) {
      offer_block.template operator()<true>(base, block_end);
    } else {
      offer_block.template operator()<false>(base, block_end);
    }
    if (candidates.size() > 4 * k + 4096) drop_below_threshold();
  }
  accumulators.Release();
  drop_below_threshold();

  // Scored from their vectors by decreasing upper bound, until the next
  // upper bound is below the worst of k exact results.
  std::sort(candidates.begin(), candidates.end(),
            [](const Candidate& a, const Candidate& b) { return a.high > b.high; });
  BestResults best(k, /*lower_is_better=*/false);
  for (const Candidate& candidate : candidates) {
    if (best.full() && candidate.high < best.worst().score) break;
    const double score = Score(query, entries_.find(candidate.entry)->second->bow, kType);
    if (score >= min_score) best.Offer({candidate.entry, score, candidate.common, {}});
  }
  return best.Take();
}

namespace {

constexpr char kSnapshotMagic[8] = {'H', 'B', 'R', 'B', 'P', 'D', 'B', '\0'};
// Version 4 streams: each entry tagged, the count after the entries. Version
// 3 put the count first; versions 1 (no geometry) and 2 carried zlib's CRC-32,
// still verified when they are read.
constexpr std::uint32_t kSnapshotVersion = 4;
constexpr std::uint8_t kEntryTag = 1;
constexpr std::uint8_t kEndTag = 0;
constexpr std::size_t kEncoderFlushBytes = 1u << 20;
// Entries taken from the index per lock hold while a snapshot is written.
constexpr std::size_t kSnapshotBatch = 256;

}  // namespace

SnapshotEncoder::SnapshotEncoder(Sink sink, std::uint32_t vocabulary_checksum, ScoringType scoring,
                                 EntryId next_id)
    : sink_(std::move(sink)) {
  ByteWriter header;
  header.Bytes(kSnapshotMagic, sizeof(kSnapshotMagic));
  header.U32(kSnapshotVersion);
  header.U32(vocabulary_checksum);
  header.I32(static_cast<std::int32_t>(scoring));
  header.U64(next_id);
  buffer_ = header.Take();
}

void SnapshotEncoder::Add(EntryId id, const PlaceEntry& entry) {
  ByteWriter w(64 + entry.metadata.data.size() + entry.geometry.size() + 12 * entry.bow.size());
  w.U8(kEntryTag);
  w.U64(id);
  w.F64(entry.metadata.timestamp);
  w.SizedString(entry.metadata.data);
  w.U32(static_cast<std::uint32_t>(entry.bow.size()));
  for (const BowEntry& word : entry.bow) {
    w.U32(word.word);
    w.F64(word.value);
  }
  w.SizedString(entry.geometry);
  buffer_.insert(buffer_.end(), w.bytes().begin(), w.bytes().end());
  ++count_;
  if (buffer_.size() >= kEncoderFlushBytes) Flush();
}

void SnapshotEncoder::Flush() {
  crc_ = Crc32c(buffer_.data(), buffer_.size(), crc_);
  sink_(buffer_.data(), buffer_.size());
  bytes_ += buffer_.size();
  buffer_.clear();
}

void SnapshotEncoder::Finish() {
  ByteWriter end;
  end.U8(kEndTag);
  end.U64(count_);
  buffer_.insert(buffer_.end(), end.bytes().begin(), end.bytes().end());
  Flush();
  ByteWriter crc;
  crc.U32(crc_);
  sink_(crc.bytes().data(), crc.size());
  bytes_ += crc.size();
}

void EncodeSnapshot(const PlaceIndex& index, EntryId end, SnapshotEncoder& encoder) {
  EntryId from = 0;
  while (true) {
    const auto batch = index.Range(from, end, kSnapshotBatch);
    for (const auto& [id, entry] : batch) encoder.Add(id, *entry);
    if (batch.size() < kSnapshotBatch) break;
    from = batch.back().first + 1;
  }
}

namespace {

std::string WordIdBeyond(WordId word, std::uint32_t words, std::uint32_t checksum) {
  char vocabulary[16];
  std::snprintf(vocabulary, sizeof(vocabulary), "%08x", checksum);
  return "word id " + std::to_string(word) + " beyond the " + std::to_string(words) + " words of " +
         (words == kMaxWords ? std::string("the largest vocabulary")
                             : "vocabulary " + std::string(vocabulary));
}

// What decoding a snapshot checks its entries against and keeps track of.
struct EntryChecks {
  const std::string& source;
  std::uint32_t word_limit;
  std::uint32_t checksum;
  std::optional<StoredWord>* largest;
};

// One entry of a snapshot, its vector validated.
PlaceEntryPtr DecodeEntry(ByteReader& body, std::uint32_t version, std::size_t file_size,
                          const EntryChecks& checks) {
  auto entry = std::make_shared<PlaceEntry>();
  entry->metadata.timestamp = body.F64("timestamp");
  entry->metadata.data = body.SizedString("metadata");
  const auto words = body.U32("word count");
  if (std::uint64_t{words} * 12 > body.remaining() || std::uint64_t{words} * 12 > file_size) {
    body.Fail("word count " + std::to_string(words) + " runs past the end of the file");
  }
  const std::size_t words_offset = body.offset();
  const std::uint8_t* packed = body.Bytes(std::size_t{words} * 12, "words");
  entry->bow.resize(words);
  for (std::size_t i = 0; i < words; ++i) {
    BowEntry& word = entry->bow[i];
    word.word = LoadLittleEndian<std::uint32_t>(packed + 12 * i);
    word.value = LoadLittleEndian<double>(packed + 12 * i + 4);
    if (word.word >= checks.word_limit) {
      ThrowCorruptAt(checks.source, words_offset + 12 * i,
                     WordIdBeyond(word.word, checks.word_limit, checks.checksum));
    }
  }
  try {
    ValidateBow(entry->bow);
  } catch (const Error& e) {
    body.Fail(e.what());
  }
  if (words > 0 && checks.largest &&
      (!*checks.largest || entry->bow.back().word > (*checks.largest)->id)) {
    *checks.largest = StoredWord{
        entry->bow.back().word,
        checks.source + ": offset " + std::to_string(words_offset + 12 * (std::size_t{words} - 1))};
  }
  if (version >= 2) entry->geometry = body.SizedString("geometry");
  return entry;
}

}  // namespace

std::unique_ptr<PlaceIndex> DecodeSnapshot(const std::uint8_t* data, std::size_t size,
                                           const std::string& source,
                                           const std::optional<VocabularyWords>& vocabulary,
                                           std::optional<StoredWord>* largest) {
  if (largest) largest->reset();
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
  auto index = std::make_unique<PlaceIndex>(checksum, static_cast<ScoringType>(scoring));
  const EntryChecks checks{source, WordLimit(vocabulary, checksum), checksum, largest};
  const auto next_id = body.U64("next id");
  if (next_id > kMaxEntryId + 1) body.Fail("next id " + std::to_string(next_id) + " out of range");
  // Decoded whole, then indexed in one batch: every posting list is sized
  // once instead of growing entry by entry.
  std::vector<std::pair<EntryId, PlaceEntryPtr>> decoded;
  std::uint64_t count = 0;
  bool first = true;
  EntryId previous = 0;
  auto read_entry = [&] {
    const auto id = body.U64("entry id");
    if (id >= next_id || (!first && id <= previous)) body.Fail("entry ids out of order");
    first = false;
    previous = id;
    decoded.emplace_back(id, DecodeEntry(body, version, size, checks));
  };
  if (version >= 4) {
    while (true) {
      const auto tag = body.U8("entry tag");
      if (tag == kEndTag) break;
      if (tag != kEntryTag) body.Fail("unknown entry tag " + std::to_string(tag));
      read_entry();
      ++count;
    }
    if (body.U64("entry count") != count) body.Fail("entry count does not match the entries");
  } else {
    count = body.U64("entry count");
    if (count > next_id) body.Fail("more entries than ids");
    for (std::uint64_t i = 0; i < count; ++i) read_entry();
  }
  if (body.offset() != size - 4) body.Fail("trailing bytes");
  index->InsertBatch(std::move(decoded));
  index->AdvanceNextId(next_id);
  return index;
}

}  // namespace hbrb
