// The place index as it was before its posting lists were compacted: 12-byte
// postings (32-bit entry id, the weight as a double) in one std::vector per
// word. Kept for the tests and the benchmark, as the reference the compact
// index (hbrb/place/place_index.h) is measured and checked against.
#include "baseline_place_index.h"

#include <algorithm>
#include <cmath>
#include <mutex>

#include "hbrb/core/scoring.h"
#include "hbrb/util/error.h"

namespace hbrb {

BaselinePlaceIndex::BaselinePlaceIndex(ScoringType scoring) : scoring_(scoring) {}

std::vector<BaselinePlaceIndex::Posting>& BaselinePlaceIndex::Postings(WordId word) {
  const std::size_t chunk = word >> kChunkBits;
  if (chunk >= inverted_.size()) inverted_.resize(chunk + 1);
  if (!inverted_[chunk]) inverted_[chunk] = std::make_unique<PostingChunk>();
  return (*inverted_[chunk])[word & (kWordsPerChunk - 1)];
}

const std::vector<BaselinePlaceIndex::Posting>* BaselinePlaceIndex::FindPostings(
    WordId word) const {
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

void BaselinePlaceIndex::Insert(EntryId id, PlaceEntryPtr entry) {
  std::unique_lock lock(mutex_);
  if (id < next_id_ || id > kMaxEntryId) ThrowOutOfOrder(id, next_id_);
  InsertLocked(id, entry);
  entries_.emplace_hint(entries_.end(), id, std::move(entry));
  next_id_ = id + 1;
}

void BaselinePlaceIndex::InsertBatch(std::vector<std::pair<EntryId, PlaceEntryPtr>> entries) {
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

void BaselinePlaceIndex::InsertStagedLocked(
    const std::vector<std::pair<EntryId, PlaceEntryPtr>>& entries) {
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

void BaselinePlaceIndex::InsertLocked(EntryId id, const PlaceEntryPtr& entry) {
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

bool BaselinePlaceIndex::Erase(EntryId id) {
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

std::size_t BaselinePlaceIndex::size() const {
  std::shared_lock lock(mutex_);
  return entries_.size();
}

std::size_t BaselinePlaceIndex::posting_bytes() const {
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

std::vector<DatabaseQueryResult> BaselinePlaceIndex::Query(
    const BowVector& query, const DatabaseQueryOptions& options) const {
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

}  // namespace hbrb
