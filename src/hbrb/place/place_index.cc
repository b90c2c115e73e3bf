#include "hbrb/place/place_index.h"

#include <zlib.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <mutex>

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

PlaceIndex::PlaceIndex(std::uint32_t vocabulary_checksum, ScoringType scoring)
    : vocabulary_checksum_(vocabulary_checksum), scoring_(scoring) {}

std::vector<PlaceIndex::Posting>& PlaceIndex::Postings(WordId word) {
  const std::size_t chunk = word >> kChunkBits;
  if (chunk >= inverted_.size()) inverted_.resize(chunk + 1);
  if (!inverted_[chunk]) inverted_[chunk] = std::make_unique<PostingChunk>();
  return (*inverted_[chunk])[word & (kWordsPerChunk - 1)];
}

const std::vector<PlaceIndex::Posting>* PlaceIndex::FindPostings(WordId word) const {
  const std::size_t chunk = word >> kChunkBits;
  if (chunk >= inverted_.size() || !inverted_[chunk]) return nullptr;
  return &(*inverted_[chunk])[word & (kWordsPerChunk - 1)];
}

namespace {

[[noreturn]] void ThrowOutOfOrder(EntryId id, EntryId next_id) {
  throw Error(ErrorCode::kInvalidArgument, "place index: entry id " + std::to_string(id) +
                                               " out of order (next id " +
                                               std::to_string(next_id) + ")");
}

}  // namespace

void PlaceIndex::Insert(EntryId id, PlaceEntryPtr entry) {
  std::unique_lock lock(mutex_);
  if (id < next_id_ || id > kMaxEntryId) ThrowOutOfOrder(id, next_id_);
  InsertLocked(id, entry);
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
  // Each list grown once to hold the batch, with an eighth to spare so that
  // the adds that follow do not all double their lists at once. Not worth
  // a pass over every word for a few entries (a log's adds between erases).
  constexpr std::size_t kSizedBatch = 256;
  if (entries.size() >= kSizedBatch) {
    // Every list (and chunk) the staging below fills is made here.
    std::vector<std::uint32_t> counts(std::size_t{largest_word} + 1, 0);
    for (const auto& [id, entry] : entries) {
      for (const BowEntry& word : entry->bow) ++counts[word.word];
    }
    for (std::size_t word = 0; word < counts.size(); ++word) {
      if (counts[word] == 0) continue;
      std::vector<Posting>& postings = Postings(static_cast<WordId>(word));
      const std::size_t needed = postings.size() + counts[word];
      if (needed > postings.capacity()) postings.reserve(needed + counts[word] / 8);
    }
  }
  if (entries.size() < kSizedBatch) {
    for (auto& [id, entry] : entries) InsertLocked(id, entry);
  } else {
    InsertStagedLocked(entries);
  }
  for (auto& [id, entry] : entries) entries_.emplace_hint(entries_.end(), id, std::move(entry));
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
    double value;
  };
  constexpr std::size_t kGroupEntries = 4096;
  std::vector<std::size_t> chunk_start;
  std::vector<Staged> staged;
  for (std::size_t group = 0; group < entries.size(); group += kGroupEntries) {
    const std::size_t group_end = std::min(entries.size(), group + kGroupEntries);
    chunk_start.assign(inverted_.size() + 1, 0);
    std::size_t total = 0;
    for (std::size_t i = group; i < group_end; ++i) {
      for (const BowEntry& word : entries[i].second->bow) ++chunk_start[(word.word >> kChunkBits) + 1];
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
        staged[fill[word.word >> kChunkBits]++] = Staged{word.word, posting_id, word.value};
      }
    }
    for (std::size_t chunk = 0; chunk + 1 < chunk_start.size(); ++chunk) {
      if (chunk_start[chunk] == chunk_start[chunk + 1]) continue;
      PostingChunk& lists = *inverted_[chunk];
      for (std::size_t k = chunk_start[chunk]; k < chunk_start[chunk + 1]; ++k) {
        lists[staged[k].word & (kWordsPerChunk - 1)].push_back(
            Posting{staged[k].entry, staged[k].value});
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
  for (std::size_t i = 0; i < n; ++i) {
    if (i + kHeaderAhead < n) __builtin_prefetch(&Postings(bow[i + kHeaderAhead].word));
    if (i + kTailAhead < n) {
      const std::vector<Posting>& ahead = Postings(bow[i + kTailAhead].word);
      __builtin_prefetch(ahead.data() + ahead.size(), 1);
    }
    Postings(bow[i].word).push_back(Posting{posting_id, bow[i].value});
  }
}

bool PlaceIndex::Erase(EntryId id) {
  std::unique_lock lock(mutex_);
  const auto entry = entries_.find(id);
  if (entry == entries_.end()) return false;
  for (const BowEntry& word : entry->second->bow) {
    std::vector<Posting>& postings = Postings(word.word);
    auto it = std::lower_bound(postings.begin(), postings.end(), id,
                               [](const Posting& p, EntryId value) { return p.entry < value; });
    if (it != postings.end() && it->entry == id) postings.erase(it);
    if (postings.empty()) postings.shrink_to_fit();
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
  std::size_t bytes = inverted_.capacity() * sizeof(inverted_[0]);
  for (const auto& chunk : inverted_) {
    if (!chunk) continue;
    bytes += sizeof(PostingChunk);
    for (const std::vector<Posting>& list : *chunk) bytes += list.capacity() * sizeof(Posting);
  }
  return bytes;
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

std::vector<DatabaseQueryResult> PlaceIndex::Query(const BowVector& query,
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
        score = Score(query, entries_.find(id)->second->bow, scoring_);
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
    result.metadata = entries_.find(result.entry)->second->metadata;
  return best;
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

SnapshotEncoder::SnapshotEncoder(Sink sink, std::uint32_t vocabulary_checksum,
                                 ScoringType scoring, EntryId next_id)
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
  return "word id " + std::to_string(word) + " beyond the " + std::to_string(words) +
         " words of " + (words == kMaxWords ? std::string("the largest vocabulary")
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
    *checks.largest = StoredWord{entry->bow.back().word,
                                 checks.source + ": offset " +
                                     std::to_string(words_offset + 12 * (std::size_t{words} - 1))};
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
