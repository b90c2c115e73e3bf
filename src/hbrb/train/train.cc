#include "hbrb/train/train.h"

#include <sys/resource.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstring>
#include <deque>
#include <limits>
#include <memory>
#include <mutex>
#include <numeric>
#include <utility>

#include "hbrb/core/dbow2_order.h"
#include "hbrb/train/train_internal.h"
#include "hbrb/util/error.h"
#include "hbrb/util/thread_pool.h"

namespace hbrb {
namespace {

using train_internal::kByteTableFloatsPerGroup;
using train_internal::kTableFloatsPerGroup;
using train_internal::LaneGroups;
using train_internal::TrainKernels;
using Clock = std::chrono::steady_clock;

// Descriptors per chunk of the work inside one node. Fixed, so that the split
// never depends on the thread count.
constexpr std::size_t kChunk = 16384;
// Nodes at least this large are clustered by all threads together.
constexpr std::size_t kSharedNodeMin = 32768;
// Nodes at least this large use byte tables (costlier to build) for the real
// assignment, smaller ones nibble tables.
constexpr std::size_t kByteTableMin = 2048;
// Nodes at most this large run the real k-means on their members' pairwise
// bit overlaps (NodeClusterer::GramKMeans) instead of tables and bit counts,
// whose fixed cost per iteration (k x 256 table entries and counts) would
// exceed the work on the members themselves.
constexpr std::size_t kGramMax = 128;

// The relative stopping rule: an iteration that lowered the objective from
// `previous` (negative before the first) to `current` by at most `tolerance`
// of it settles the clustering; tolerance 0 never does.
bool Settled(double previous, double current, double tolerance) {
  return tolerance > 0 && previous >= 0 && previous - current <= tolerance * previous;
}

std::uint64_t Mix(std::uint64_t z) {
  z += 0x9E3779B97F4A7C15ull;
  z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
  z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
  return z ^ (z >> 31);
}

class Rng {
 public:
  explicit Rng(std::uint64_t seed) : state_(seed) {}
  std::uint64_t Next() {
    state_ += 0x9E3779B97F4A7C15ull;
    return Mix(state_);
  }
  // Uniform in [0, n), n >= 1.
  std::uint64_t Below(std::uint64_t n) { return Next() % n; }

 private:
  std::uint64_t state_;
};

// Reports progress and checks for cancellation; safe to call from any thread.
class Monitor {
 public:
  Monitor(const TrainCallbacks& callbacks, std::size_t total)
      : callbacks_(callbacks), start_(Clock::now()), total_(total) {}

  void Check() {
    if (cancelled_.load(std::memory_order_relaxed) ||
        (callbacks_.cancel != nullptr && callbacks_.cancel->load(std::memory_order_relaxed))) {
      cancelled_.store(true);
      throw Error(ErrorCode::kCancelled, "vocabulary training cancelled");
    }
  }

  // Adds processed descriptors and reports when the interval has passed.
  void Tick(std::size_t processed = 0) {
    if (processed != 0) processed_.fetch_add(processed, std::memory_order_relaxed);
    Check();
    if (!callbacks_.on_progress && !callbacks_.keep_going) return;
    const double now = Seconds();
    if (now - last_report_.load(std::memory_order_relaxed) < callbacks_.progress_interval_seconds)
      return;
    std::unique_lock<std::mutex> lock(mutex_, std::try_to_lock);
    if (!lock.owns_lock()) return;
    last_report_.store(now);
    Report(now);
    Check();
  }

  void Report(double now) {
    TrainProgress progress;
    progress.stage = stage_;
    progress.level = level_.load();
    progress.nodes_done = nodes_.load();
    progress.descriptors_processed = processed_.load();
    progress.descriptors_total = total_;
    progress.elapsed_seconds = now;
    if (progress.descriptors_processed > 0 && stage_ == "clustering") {
      const double done = static_cast<double>(progress.descriptors_processed);
      progress.remaining_seconds = now * (static_cast<double>(total_) - done) / done;
    }
    if (callbacks_.on_progress) callbacks_.on_progress(progress);
    if (callbacks_.keep_going && !callbacks_.keep_going()) cancelled_.store(true);
  }

  void ForceReport() {
    std::lock_guard<std::mutex> lock(mutex_);
    if (!callbacks_.on_progress && !callbacks_.keep_going) return;
    const double now = Seconds();
    last_report_.store(now);
    Report(now);
    Check();
  }

  double Seconds() const { return std::chrono::duration<double>(Clock::now() - start_).count(); }
  void SetLevel(int level) { level_.store(level); }
  void SetNodes(std::size_t nodes) { nodes_.store(nodes); }
  void SetStage(const std::string& stage) {
    std::lock_guard<std::mutex> lock(mutex_);
    stage_ = stage;
  }

 private:
  const TrainCallbacks& callbacks_;
  Clock::time_point start_;
  std::size_t total_;
  std::atomic<std::size_t> processed_{0};
  std::atomic<std::size_t> nodes_{1};
  std::atomic<int> level_{0};
  std::atomic<double> last_report_{-1e9};
  std::atomic<bool> cancelled_{false};
  std::mutex mutex_;
  std::string stage_ = "clustering";
};

// Runs fn(chunk, begin, end) over fixed chunks of [0, m), on the pool when one
// is given, in order otherwise.
template <typename Fn>
void ForChunks(ThreadPool* pool, std::size_t m, Fn&& fn) {
  const std::size_t chunks = (m + kChunk - 1) / kChunk;
  auto run = [&](std::size_t c) {
    const std::size_t begin = c * kChunk;
    fn(c, begin, std::min(m, begin + kChunk));
  };
  if (pool == nullptr || chunks <= 1) {
    for (std::size_t c = 0; c < chunks; ++c) run(c);
  } else {
    pool->For(chunks, run);
  }
}

std::size_t ChunkCount(std::size_t m) { return (m + kChunk - 1) / kChunk; }

// The members of one node, contiguous in the work arrays.
struct NodeData {
  const std::uint8_t* x = nullptr;  // m packed descriptors.
  std::size_t m = 0;
  std::uint8_t* labels = nullptr;       // m labels (output).
  std::uint8_t* prev_labels = nullptr;  // m bytes of scratch.
  std::uint32_t* distances = nullptr;   // m integers of scratch.
  std::uint64_t key = 0;                // Seed of this node's random choices.
};

// What clustering a node produced: one descriptor and one size per child,
// labels (child indices) in NodeData::labels.
struct Split {
  std::vector<Descriptor> children;
  std::vector<std::size_t> sizes;
};

class NodeClusterer {
 public:
  NodeClusterer(const TrainOptions& options, const TrainKernels& kernels, Monitor* monitor,
                ThreadPool* pool)
      : options_(options), kernels_(kernels), k_(options.k), monitor_(monitor), pool_(pool) {}

  Split Cluster(const NodeData& node) {
    switch (options_.clusterer) {
      case Clusterer::kHbrb: {
        RealKMeans(node);
        return SplitFromCounts();
      }
      case Clusterer::kLocalBrb: {
        RealKMeans(node);
        Split split = SplitFromCounts();
        RegroupHamming(node, &split);
        return split;
      }
      case Clusterer::kKMajority: {
        std::vector<Descriptor> centres = SeedBinaryDx(node);
        return HammingLloyd(node, std::move(centres), options_.max_iterations, false);
      }
      case Clusterer::kConsistent: {
        RealKMeans(node);
        Split split = SplitFromCounts();
        return HammingLloyd(node, std::move(split.children), options_.polish_iterations, true,
                            options_.relative_tolerance);
      }
    }
    throw Error(ErrorCode::kInternal, "unknown clusterer");
  }

 private:
  const std::uint8_t* Row(const NodeData& node, std::size_t i) const { return node.x + i * 32; }

  // Index of the point chosen with probability proportional to its distance.
  std::size_t PickWeighted(const NodeData& node, std::uint64_t sum, Rng* rng) const {
    if (sum == 0) return static_cast<std::size_t>(rng->Below(node.m));
    const std::uint64_t target = rng->Below(sum);
    std::uint64_t cumulative = 0;
    for (std::size_t i = 0; i < node.m; ++i) {
      cumulative += node.distances[i];
      if (cumulative > target) return i;
    }
    return node.m - 1;
  }

  // Sum over points of min(distances[i], H(x_i, point)); updates the
  // distances when `update`.
  std::uint64_t MinDistanceSum(const NodeData& node, const std::uint8_t* point, bool update) {
    std::vector<std::uint64_t> sums(ChunkCount(node.m), 0);
    ForChunks(pool_, node.m, [&](std::size_t c, std::size_t begin, std::size_t end) {
      std::uint32_t d[kChunk];
      kernels_.hamming_to_point(Row(node, begin), end - begin, point, d);
      std::uint64_t s = 0;
      for (std::size_t i = begin; i < end; ++i) {
        const std::uint32_t v = std::min(node.distances[i], d[i - begin]);
        if (update) node.distances[i] = v;
        s += v;
      }
      sums[c] = s;
    });
    std::uint64_t total = 0;
    for (std::uint64_t s : sums) total += s;
    return total;
  }

  // k-means++ seeds (as OpenCV: `trials` candidates per centre, the one giving
  // the smallest potential kept). Distances between 0/1 points are Hamming.
  std::vector<std::size_t> SeedPlusPlus(const NodeData& node, int trials, Rng* rng) {
    std::vector<std::size_t> seeds;
    seeds.push_back(static_cast<std::size_t>(rng->Below(node.m)));
    std::fill(node.distances, node.distances + node.m, std::numeric_limits<std::uint32_t>::max());
    std::uint64_t sum = MinDistanceSum(node, Row(node, seeds[0]), true);
    for (int c = 1; c < k_; ++c) {
      std::size_t best = 0;
      std::uint64_t best_sum = std::numeric_limits<std::uint64_t>::max();
      for (int t = 0; t < trials; ++t) {
        const std::size_t candidate = PickWeighted(node, sum, rng);
        const std::uint64_t s = trials == 1 ? 0 : MinDistanceSum(node, Row(node, candidate), false);
        if (s < best_sum) {
          best_sum = s;
          best = candidate;
        }
      }
      seeds.push_back(best);
      sum = MinDistanceSum(node, Row(node, best), true);
      monitor_->Check();
    }
    return seeds;
  }

  // Runs assign(begin, end) over the members, chunk by chunk, and keeps the
  // per-chunk bit counts of the clusters up to date: recounted from scratch,
  // or (when `incremental`, the counts holding the previous labels) updated
  // for the members whose label changed. Counts are integers, so both ways
  // give the same counts_ and sizes_. Returns how many labels changed.
  template <typename AssignFn>
  std::size_t AssignAndCount(const NodeData& node, bool incremental, AssignFn&& assign) {
    const std::size_t chunks = ChunkCount(node.m);
    const std::size_t stride = static_cast<std::size_t>(k_) * 256;
    if (!incremental) chunk_counts_.assign(chunks * stride, 0);
    std::vector<std::size_t> changed(chunks, 0);
    ForChunks(pool_, node.m, [&](std::size_t c, std::size_t begin, std::size_t end) {
      std::uint32_t* counts = chunk_counts_.data() + c * stride;
      if (!incremental) {
        assign(begin, end);
        kernels_.accumulate_bits(Row(node, begin), end - begin, node.labels + begin, k_, counts);
        changed[c] = end - begin;
        return;
      }
      std::memcpy(node.prev_labels + begin, node.labels + begin, end - begin);
      assign(begin, end);
      changed[c] = kernels_.update_bits_for_changed(
          Row(node, begin), end - begin, node.labels + begin, node.prev_labels + begin, k_, counts);
    });
    ReduceCounts(node, chunks);
    std::size_t total = 0;
    for (std::size_t n : changed) total += n;
    return total;
  }

  // Assigns every member to its nearest real centroid and counts the bits of
  // each cluster into counts_ and sizes_.
  void AssignRealAndCount(const NodeData& node, bool incremental) {
    const int groups = LaneGroups(k_);
    const bool bytes = node.m >= kByteTableMin;
    const bool bounded = groups == 1;
    if (bounded && !incremental) {
      upper_.assign(node.m, 0.f);
      lower_.assign(node.m, 0.f);
      shifts_.assign(k_, std::numeric_limits<float>::infinity());
      std::fill(node.labels, node.labels + node.m, std::uint8_t{0});
    }
    const std::size_t per_group = bytes ? kByteTableFloatsPerGroup : kTableFloatsPerGroup;
    tables_.resize(groups * per_group + 16);
    bias_.resize(groups * 16 + 16);
    float* tables = Aligned(tables_.data());
    float* bias = Aligned(bias_.data());
    if (bytes) {
      kernels_.build_byte_tables(centroids_.data(), k_, tables, bias);
    } else {
      kernels_.build_nibble_tables(centroids_.data(), k_, tables, bias);
    }
    AssignAndCount(node, incremental, [&](std::size_t begin, std::size_t end) {
      if (bounded) {
        kernels_.assign_real_bounded(Row(node, begin), end - begin, bytes, tables, bias, k_,
                                     shifts_.data(), node.labels + begin, upper_.data() + begin,
                                     lower_.data() + begin);
      } else if (bytes) {
        kernels_.assign_real_bytes(Row(node, begin), end - begin, tables, bias, k_,
                                   node.labels + begin, nullptr);
      } else {
        kernels_.assign_real(Row(node, begin), end - begin, tables, bias, k_, node.labels + begin,
                             nullptr);
      }
    });
  }

  void ReduceCounts(const NodeData& node, std::size_t chunks) {
    counts_.assign(static_cast<std::size_t>(k_) * 256, 0);
    for (std::size_t c = 0; c < chunks; ++c) {
      const std::uint32_t* part = chunk_counts_.data() + c * k_ * 256;
      for (std::size_t i = 0; i < counts_.size(); ++i) counts_[i] += part[i];
    }
    sizes_.assign(k_, 0);
    for (std::size_t i = 0; i < node.m; ++i) ++sizes_[node.labels[i]];
  }

  static float* Aligned(float* p) {
    const std::uintptr_t a = reinterpret_cast<std::uintptr_t>(p);
    return reinterpret_cast<float*>((a + 63) / 64 * 64);
  }

  // Adds (sign +1) or removes (-1) the bits of x in the counts of a cluster;
  // unsigned wrap-around makes a removal exact.
  static void AddBits(std::uint32_t* counts, const std::uint8_t* x, int cluster, int sign) {
    std::uint32_t* row = counts + static_cast<std::size_t>(cluster) * 256;
    const std::uint32_t delta = static_cast<std::uint32_t>(sign);
    for (int b = 0; b < 32; ++b) {
      unsigned v = x[b];
      while (v != 0) {
        const int low = __builtin_ctz(v);
        row[8 * b + 7 - low] += delta;
        v &= v - 1;
      }
    }
  }

  // Moves, into every empty cluster, the member of the largest cluster
  // farthest from that cluster's centre (its real mean, or its binary centre
  // when `binary`).
  bool FixEmptyClusters(const NodeData& node, bool binary, std::vector<Descriptor>* centres) {
    bool fixed = false;
    for (int empty = 0; empty < k_; ++empty) {
      if (sizes_[empty] != 0) continue;
      int largest = 0;
      for (int c = 1; c < k_; ++c) {
        if (sizes_[c] > sizes_[largest]) largest = c;
      }
      if (sizes_[largest] < 2) break;
      std::vector<float> mean(256, 0.f);
      for (int i = 0; i < 256; ++i) {
        mean[i] = static_cast<float>(static_cast<double>(counts_[largest * 256 + i]) /
                                     static_cast<double>(sizes_[largest]));
      }
      std::vector<float> table(kTableFloatsPerGroup + 16), bias(32);
      float* t = Aligned(table.data());
      float* b = Aligned(bias.data());
      if (!binary) kernels_.build_nibble_tables(mean.data(), 1, t, b);
      const std::size_t chunks = ChunkCount(node.m);
      std::vector<std::pair<double, std::size_t>> far(chunks, {-1.0, 0});
      ForChunks(pool_, node.m, [&](std::size_t c, std::size_t begin, std::size_t end) {
        std::vector<float> d(end - begin);
        std::vector<std::uint32_t> hd(end - begin);
        std::vector<std::uint8_t> dummy(end - begin);
        if (binary) {
          kernels_.hamming_to_point(Row(node, begin), end - begin, (*centres)[largest].data(),
                                    hd.data());
        } else {
          kernels_.assign_real(Row(node, begin), end - begin, t, b, 1, dummy.data(), d.data());
        }
        std::pair<double, std::size_t> best{-1.0, 0};
        for (std::size_t i = begin; i < end; ++i) {
          if (node.labels[i] != largest) continue;
          const double v = binary ? hd[i - begin] : d[i - begin];
          if (v >= best.first) best = {v, i};
        }
        far[c] = best;
      });
      std::pair<double, std::size_t> farthest{-1.0, 0};
      for (const auto& f : far) {
        if (f.first >= 0 && f.first >= farthest.first) farthest = f;
      }
      const std::size_t i = farthest.second;
      node.labels[i] = static_cast<std::uint8_t>(empty);
      if (!upper_.empty() && !binary) upper_[i] = std::numeric_limits<float>::infinity();
      --sizes_[largest];
      ++sizes_[empty];
      AddBits(counts_.data(), Row(node, i), largest, -1);
      AddBits(counts_.data(), Row(node, i), empty, +1);
      std::uint32_t* chunk = chunk_counts_.data() + (i / kChunk) * k_ * 256;
      AddBits(chunk, Row(node, i), largest, -1);
      AddBits(chunk, Row(node, i), empty, +1);
      if (binary) std::memcpy((*centres)[empty].data(), Row(node, i), 32);
      fixed = true;
    }
    return fixed;
  }

  // OpenCV-style real k-means; leaves labels, counts_ and sizes_ of the final
  // assignment, the centroids being the means of those clusters.
  void RealKMeans(const NodeData& node) {
    Rng rng(node.key);
    const std::vector<std::size_t> seeds =
        SeedPlusPlus(node, std::max(1, options_.seeding_candidates), &rng);
    if (node.m <= kGramMax) {
      GramKMeans(node, seeds);
      return;
    }
    centroids_.assign(static_cast<std::size_t>(k_) * 256, 0.f);
    for (int c = 0; c < k_; ++c) {
      const std::uint8_t* s = Row(node, seeds[c]);
      for (int i = 0; i < 256; ++i) centroids_[c * 256 + i] = (s[i / 8] >> (7 - i % 8)) & 1;
    }
    const int max_iterations = std::max(options_.max_iterations, 2);
    int iteration = 1;
    AssignRealAndCount(node, false);
    std::vector<float> previous;
    // The objective after the previous iteration's update; negative before.
    double previous_objective = -1;
    for (;;) {
      monitor_->Tick();
      const bool fixed = FixEmptyClusters(node, false, nullptr);
      const double objective = Objective();
      const bool settled =
          !fixed && Settled(previous_objective, objective, options_.relative_tolerance);
      previous_objective = objective;
      previous.swap(centroids_);
      centroids_.resize(static_cast<std::size_t>(k_) * 256);
      double max_shift = 0;
      for (int c = 0; c < k_; ++c) {
        const float* before = previous.data() + c * 256;
        float* after = centroids_.data() + c * 256;
        if (sizes_[c] == 0) {
          std::memcpy(after, before, 256 * sizeof(float));
        } else {
          const std::uint32_t* count = counts_.data() + c * 256;
          const double size = static_cast<double>(sizes_[c]);
          for (int i = 0; i < 256; ++i) {
            after[i] = static_cast<float>(static_cast<double>(count[i]) / size);
          }
        }
        // Four running sums (a fixed order, so any build gives the same bits).
        double sums[4] = {0, 0, 0, 0};
        for (int i = 0; i < 256; i += 4) {
          for (int j = 0; j < 4; ++j) {
            const double delta = static_cast<double>(after[i + j]) - before[i + j];
            sums[j] += delta * delta;
          }
        }
        const double shift = (sums[0] + sums[1]) + (sums[2] + sums[3]);
        max_shift = std::max(max_shift, shift);
        if (!shifts_.empty()) {
          shifts_[c] = static_cast<float>(std::sqrt(shift) * (1.0 + 1e-6)) + 1e-6f;
        }
      }
      if (++iteration >= max_iterations || max_shift <= options_.tolerance || settled) break;
      AssignRealAndCount(node, true);
    }
  }

  // RealKMeans for a node of at most kGramMax members, in exact integers.
  // Every centroid is the mean of a set P of members (a seed alone at first),
  // so with G_ij = |x_i AND x_j| (the Gram matrix of the 0/1 members),
  //   ||x_i - mean(P)||^2 = (N^2 G_ii - 2 N S_i + T) / N^2,
  //   N = |P|, S_i = sum over l in P of G_il, T = sum over j in P of S_j.
  // Assignments compare these rationals exactly (ties to the lowest index);
  // the objective, the stopping tests and the empty-cluster repair are those
  // of the table path, computed from the same integers. Leaves labels,
  // counts_ and sizes_ as RealKMeans does.
  void GramKMeans(const NodeData& node, const std::vector<std::size_t>& seeds) {
    const std::size_t m = node.m;
    const std::size_t k = static_cast<std::size_t>(k_);
    // |a AND b| = (|a| + |b| - H(a, b)) / 2, with the level's Hamming kernel.
    gram_.resize(m * m);
    std::uint32_t bits[kGramMax], distances[kGramMax];
    const Descriptor zero{};
    kernels_.hamming_to_point(node.x, m, zero.data(), bits);
    for (std::size_t i = 0; i < m; ++i) {
      kernels_.hamming_to_point(node.x, m, Row(node, i), distances);
      for (std::size_t j = 0; j < m; ++j) {
        gram_[i * m + j] = static_cast<std::uint16_t>((bits[i] + bits[j] - distances[j]) / 2);
      }
    }
    // The centroids' sets: S (m x k), T and N per cluster.
    std::vector<std::int64_t> s(m * k), t(k), n(k);
    for (std::size_t c = 0; c < k; ++c) {
      for (std::size_t i = 0; i < m; ++i) s[i * k + c] = gram_[i * m + seeds[c]];
      t[c] = gram_[seeds[c] * m + seeds[c]];
      n[c] = 1;
    }
    // The same for the clusters of the current labels, and their set bits.
    std::vector<std::int64_t> s_now(m * k), t_now(k), n_now(k), ones_now(k);
    const auto assign = [&] {
      for (std::size_t i = 0; i < m; ++i) {
        const std::int64_t own = gram_[i * m + i];
        std::size_t best = 0;
        std::int64_t best_num = 0, best_den = 1;
        for (std::size_t c = 0; c < k; ++c) {
          const std::int64_t num = n[c] * n[c] * own - 2 * n[c] * s[i * k + c] + t[c];
          const std::int64_t den = n[c] * n[c];
          if (c == 0 || num * best_den < best_num * den) {
            best = c;
            best_num = num;
            best_den = den;
          }
        }
        node.labels[i] = static_cast<std::uint8_t>(best);
      }
    };
    const auto measure = [&] {
      std::fill(s_now.begin(), s_now.end(), 0);
      std::fill(t_now.begin(), t_now.end(), 0);
      std::fill(n_now.begin(), n_now.end(), 0);
      std::fill(ones_now.begin(), ones_now.end(), 0);
      for (std::size_t i = 0; i < m; ++i) {
        const std::uint16_t* row = gram_.data() + i * m;
        std::int64_t* out = s_now.data() + i * k;
        for (std::size_t l = 0; l < m; ++l) out[node.labels[l]] += row[l];
      }
      for (std::size_t j = 0; j < m; ++j) {
        t_now[node.labels[j]] += s_now[j * k + node.labels[j]];
        ++n_now[node.labels[j]];
        ones_now[node.labels[j]] += gram_[j * m + j];
      }
    };
    const int max_iterations = std::max(options_.max_iterations, 2);
    int iteration = 1;
    assign();
    double previous_objective = -1;
    for (;;) {
      monitor_->Tick();
      measure();
      const bool fixed = FixEmptyGram(node, &n_now);
      if (fixed) measure();
      double objective = 0;
      for (std::size_t c = 0; c < k; ++c) {
        if (n_now[c] == 0) continue;
        objective += static_cast<double>(ones_now[c]) -
                     static_cast<double>(t_now[c]) / static_cast<double>(n_now[c]);
      }
      const bool settled =
          !fixed && Settled(previous_objective, objective, options_.relative_tolerance);
      previous_objective = objective;
      // Squared shift of each centroid, from the sets before and after.
      double max_shift = 0;
      std::vector<std::int64_t> cross(k, 0);
      for (std::size_t j = 0; j < m; ++j) cross[node.labels[j]] += s[j * k + node.labels[j]];
      for (std::size_t c = 0; c < k; ++c) {
        if (n_now[c] == 0) continue;  // An empty cluster keeps its centroid.
        const std::int64_t numerator =
            t_now[c] * n[c] * n[c] + t[c] * n_now[c] * n_now[c] - 2 * cross[c] * n_now[c] * n[c];
        const double denominator = static_cast<double>(n_now[c] * n_now[c] * n[c] * n[c]);
        max_shift = std::max(max_shift, static_cast<double>(numerator) / denominator);
        for (std::size_t i = 0; i < m; ++i) s[i * k + c] = s_now[i * k + c];
        t[c] = t_now[c];
        n[c] = n_now[c];
      }
      if (++iteration >= max_iterations || max_shift <= options_.tolerance || settled) break;
      assign();
    }
    counts_.assign(k * 256, 0);
    kernels_.accumulate_bits(node.x, m, node.labels, k_, counts_.data());
    sizes_.assign(k, 0);
    for (std::size_t i = 0; i < m; ++i) ++sizes_[node.labels[i]];
  }

  // FixEmptyClusters for GramKMeans, on the sizes `n` of the current labels
  // (updated): each empty cluster takes the member of the largest cluster
  // farthest from that cluster's mean (the last such member on a tie).
  bool FixEmptyGram(const NodeData& node, std::vector<std::int64_t>* n) {
    const std::size_t m = node.m;
    bool fixed = false;
    for (int empty = 0; empty < k_; ++empty) {
      if ((*n)[empty] != 0) continue;
      int largest = 0;
      for (int c = 1; c < k_; ++c) {
        if ((*n)[c] > (*n)[largest]) largest = c;
      }
      if ((*n)[largest] < 2) break;
      // N^2 times the squared distance to the mean, up to a term that is the
      // same for every member of the cluster: N G_ii - 2 S_i.
      std::int64_t best = std::numeric_limits<std::int64_t>::min();
      std::size_t farthest = 0;
      for (std::size_t i = 0; i < m; ++i) {
        if (node.labels[i] != largest) continue;
        std::int64_t overlap = 0;
        for (std::size_t l = 0; l < m; ++l) {
          if (node.labels[l] == largest) overlap += gram_[i * m + l];
        }
        const std::int64_t v = (*n)[largest] * gram_[i * m + i] - 2 * overlap;
        if (v >= best) {
          best = v;
          farthest = i;
        }
      }
      node.labels[farthest] = static_cast<std::uint8_t>(empty);
      --(*n)[largest];
      ++(*n)[empty];
      fixed = true;
    }
    return fixed;
  }

  // The k-means objective of the current clusters with their means as
  // centres: for 0/1 members, cluster c contributes sum over dimensions of
  // n_ci - n_ci^2 / N_c (n_ci the members with bit i set, N_c the members).
  // The terms are summed in a fixed order from integer counts.
  double Objective() const {
    double total = 0;
    for (int c = 0; c < k_; ++c) {
      if (sizes_[c] == 0) continue;
      const double size = static_cast<double>(sizes_[c]);
      std::uint64_t ones = 0, squares = 0;
      for (int i = 0; i < 256; ++i) {
        const std::uint64_t n = counts_[c * 256 + i];
        ones += n;
        squares += n * n;
      }
      total += static_cast<double>(ones) - static_cast<double>(squares) / size;
    }
    return total;
  }

  // Children from the current real clusters: binarised means (>= 0.5).
  Split SplitFromCounts() const {
    Split split;
    split.children.resize(k_);
    split.sizes.assign(sizes_.begin(), sizes_.end());
    for (int c = 0; c < k_; ++c) split.children[c] = MajorityFromCounts(c);
    return split;
  }

  Descriptor MajorityFromCounts(int c) const {
    Descriptor d{};
    const std::uint64_t n = sizes_[c];
    if (n == 0) return d;
    const std::uint32_t* count = counts_.data() + c * 256;
    for (int b = 0; b < 32; ++b) {
      unsigned byte = 0;
      for (int j = 0; j < 8; ++j) {
        byte |= static_cast<unsigned>(2 * static_cast<std::uint64_t>(count[8 * b + j]) >= n)
                << (7 - j);
      }
      d[b] = static_cast<std::uint8_t>(byte);
    }
    return d;
  }

  void AssignHammingAll(const NodeData& node, const std::vector<Descriptor>& centres) {
    ForChunks(pool_, node.m, [&](std::size_t, std::size_t begin, std::size_t end) {
      kernels_.assign_hamming(Row(node, begin), end - begin, centres[0].data(), k_,
                              node.labels + begin, nullptr);
    });
  }

  void RegroupHamming(const NodeData& node, Split* split) {
    AssignHammingAll(node, split->children);
    split->sizes.assign(k_, 0);
    for (std::size_t i = 0; i < node.m; ++i) ++split->sizes[node.labels[i]];
  }

  // DBoW2's seeding: probability proportional to D(x), one candidate.
  std::vector<Descriptor> SeedBinaryDx(const NodeData& node) {
    Rng rng(node.key);
    const std::vector<std::size_t> seeds = SeedPlusPlus(node, 1, &rng);
    std::vector<Descriptor> centres(k_);
    for (int c = 0; c < k_; ++c) std::memcpy(centres[c].data(), Row(node, seeds[c]), 32);
    return centres;
  }

  // Binary Lloyd iterations (Hamming assignment, majority update) from the
  // given centres until the assignment stops changing or the cap. The result
  // is always the Hamming assignment to the returned descriptors; with
  // `drop_empty` children without members are removed.
  //
  // When `relative_tolerance` > 0 the iterations also stop once an
  // assignment lowered the Hamming objective (the sum of members' distances to
  // their centres) by at most that fraction of the previous one; the centres
  // are then updated once more and the members reassigned to them.
  Split HammingLloyd(const NodeData& node, std::vector<Descriptor> centres, int max_iterations,
                     bool drop_empty, double relative_tolerance = 0) {
    bool labels_current = false;
    // The objective of the previous assignment; negative before the second.
    double previous_objective = -1;
    for (int iteration = 0; iteration < std::max(1, max_iterations); ++iteration) {
      monitor_->Tick();
      const std::size_t total_changed =
          AssignAndCount(node, iteration > 0, [&](std::size_t begin, std::size_t end) {
            kernels_.assign_hamming(Row(node, begin), end - begin, centres[0].data(), k_,
                                    node.labels + begin,
                                    relative_tolerance > 0 ? node.distances + begin : nullptr);
          });
      const bool fixed = FixEmptyClusters(node, true, &centres);
      if (iteration > 0 && total_changed == 0 && !fixed) {
        labels_current = true;
        break;
      }
      bool settled = false;
      if (relative_tolerance > 0 && !fixed) {
        // An integer sum, so the same whatever the chunks' threads.
        const double objective = static_cast<double>(
            std::accumulate(node.distances, node.distances + node.m, std::uint64_t{0}));
        settled = Settled(previous_objective, objective, relative_tolerance);
        previous_objective = objective;
      }
      for (int c = 0; c < k_; ++c) {
        if (sizes_[c] > 0) centres[c] = MajorityFromCounts(c);
      }
      if (settled) break;
    }
    if (!labels_current) AssignHammingAll(node, centres);
    Split split;
    std::vector<std::size_t> sizes(k_, 0);
    for (std::size_t i = 0; i < node.m; ++i) ++sizes[node.labels[i]];
    if (!drop_empty) {
      split.children = std::move(centres);
      split.sizes = std::move(sizes);
      return split;
    }
    std::uint8_t remap[256];
    for (int c = 0; c < k_; ++c) {
      if (sizes[c] == 0) continue;
      remap[c] = static_cast<std::uint8_t>(split.children.size());
      split.children.push_back(centres[c]);
      split.sizes.push_back(sizes[c]);
    }
    if (static_cast<int>(split.children.size()) != k_) {
      for (std::size_t i = 0; i < node.m; ++i) node.labels[i] = remap[node.labels[i]];
    }
    return split;
  }

  const TrainOptions& options_;
  const TrainKernels& kernels_;
  const int k_;
  Monitor* monitor_;
  ThreadPool* pool_;
  std::vector<float> centroids_;
  std::vector<std::uint16_t> gram_;  // GramKMeans: the members' pairwise bit overlaps.
  std::vector<float> tables_;
  std::vector<float> bias_;
  std::vector<std::uint32_t> counts_;
  std::vector<std::uint32_t> chunk_counts_;
  std::vector<std::size_t> sizes_;
  std::vector<float> upper_;   // Bounded assignment: distance bound to the own centre.
  std::vector<float> lower_;   // ... and to every other centre.
  std::vector<float> shifts_;  // Centre shifts since the bounds were set.
};

// A node of the tree under construction; ids are creation order (level by level).
struct BuildNode {
  std::uint32_t parent = 0;
  std::uint32_t first_child = 0;
  std::uint32_t num_children = 0;
  std::uint32_t begin = 0;  // Members: [begin, end) of the work arrays.
  std::uint32_t end = 0;
  std::uint64_t key = 0;
  Descriptor descriptor{};
};

// Reorders [begin, end) of the work arrays so that members of label 0 come
// first, then label 1, ... (in place, deterministic).
void PartitionByLabel(std::uint8_t* data, std::uint32_t* order, std::uint8_t* labels,
                      std::size_t begin, const std::vector<std::size_t>& sizes) {
  const std::size_t groups = sizes.size();
  std::vector<std::size_t> next(groups), stop(groups);
  std::size_t position = begin;
  for (std::size_t g = 0; g < groups; ++g) {
    next[g] = position;
    position += sizes[g];
    stop[g] = position;
  }
  for (std::size_t g = 0; g < groups; ++g) {
    while (next[g] < stop[g]) {
      const std::size_t i = next[g];
      const std::size_t label = labels[i];
      if (label == g) {
        ++next[g];
        continue;
      }
      const std::size_t j = next[label]++;
      std::swap_ranges(data + i * 32, data + i * 32 + 32, data + j * 32);
      std::swap(order[i], order[j]);
      std::swap(labels[i], labels[j]);
    }
  }
}

bool AllIdentical(const std::uint8_t* x, std::size_t m) {
  for (std::size_t i = 1; i < m; ++i) {
    if (std::memcmp(x, x + i * 32, 32) != 0) return false;
  }
  return true;
}

// Every clusterer, in enum order.
constexpr Clusterer kClusterers[] = {Clusterer::kHbrb, Clusterer::kKMajority, Clusterer::kLocalBrb,
                                     Clusterer::kConsistent};

// Throws Error (kInvalidArgument) unless low <= value <= high.
void CheckRange(const char* field, long long value, long long low, long long high) {
  if (value >= low && value <= high) return;
  throw Error(ErrorCode::kInvalidArgument, std::string("TrainOptions.") + field + " must be in " +
                                               std::to_string(low) + ".." + std::to_string(high) +
                                               ", got " + std::to_string(value));
}

// Throws Error (kInvalidArgument) unless value >= low.
void CheckAtLeast(const char* field, long long value, long long low) {
  if (value >= low) return;
  throw Error(ErrorCode::kInvalidArgument, std::string("TrainOptions.") + field +
                                               " must be >= " + std::to_string(low) + ", got " +
                                               std::to_string(value));
}

// Throws Error (kInvalidArgument) unless the enum's value is one of `known`.
template <typename Enum, std::size_t kCount>
void CheckEnum(const char* field, Enum value, const Enum (&known)[kCount],
               const char* (*name)(Enum)) {
  std::string names;
  for (Enum e : known) {
    if (e == value) return;
    names += std::string(names.empty() ? "" : ", ") + name(e);
  }
  throw Error(ErrorCode::kInvalidArgument, std::string("TrainOptions.") + field +
                                               " must be one of " + names + ", got " +
                                               std::to_string(static_cast<long long>(value)));
}

// The names of the clusterers, comma-separated.
std::string ClustererNames() {
  std::string names;
  for (Clusterer c : kClusterers)
    names += std::string(names.empty() ? "" : ", ") + ClustererName(c);
  return names;
}

}  // namespace

const char* ClustererName(Clusterer clusterer) {
  switch (clusterer) {
    case Clusterer::kHbrb:
      return "hbrb";
    case Clusterer::kKMajority:
      return "kmajority";
    case Clusterer::kLocalBrb:
      return "local-brb";
    case Clusterer::kConsistent:
      return "consistent";
  }
  return "unknown";
}

Clusterer ParseClusterer(const std::string& name) {
  for (Clusterer c : kClusterers) {
    if (name == ClustererName(c)) return c;
  }
  throw Error(ErrorCode::kInvalidArgument,
              "unknown clusterer '" + name + "' (expected " + ClustererNames() + ")");
}

void TrainOptions::Check() const {
  CheckRange("k", k, kTrainMinK, kTrainMaxK);
  CheckRange("L", L, kTrainMinL, kTrainMaxL);
  CheckEnum("clusterer", clusterer, kClusterers, ClustererName);
  CheckAtLeast("max_iterations", max_iterations, 1);
  if (!(tolerance >= 0)) {
    throw Error(ErrorCode::kInvalidArgument,
                "TrainOptions.tolerance must be >= 0, got " + std::to_string(tolerance));
  }
  if (!(relative_tolerance >= 0 && relative_tolerance <= 1)) {
    throw Error(ErrorCode::kInvalidArgument,
                "TrainOptions.relative_tolerance must be in 0..1, got " +
                    std::to_string(relative_tolerance));
  }
  CheckAtLeast("seeding_candidates", seeding_candidates, 1);
  CheckAtLeast("polish_iterations", polish_iterations, 1);
  CheckAtLeast("threads", threads, 0);
  CheckEnum(
      "weighting", weighting,
      {WeightingType::kTfIdf, WeightingType::kTf, WeightingType::kIdf, WeightingType::kBinary},
      WeightingName);
  CheckEnum("scoring", scoring,
            {ScoringType::kL1, ScoringType::kL2, ScoringType::kChiSquare, ScoringType::kKL,
             ScoringType::kBhattacharyya, ScoringType::kDotProduct},
            ScoringName);
  CheckEnum("simd", simd,
            {SimdLevel::kScalar, SimdLevel::kAvx2, SimdLevel::kAvx512, SimdLevel::kBest},
            SimdLevelName);
}

void TrainingSet::AddImage(const std::uint8_t* packed, std::size_t n, const std::string& name) {
  if (image_offsets.empty()) image_offsets.push_back(0);
  descriptors.insert(descriptors.end(), packed, packed + n * kDescriptorBytes);
  image_offsets.push_back(size());
  if (!name.empty() || !image_names.empty()) {
    image_names.resize(num_images() - 1);
    image_names.push_back(name);
  }
}

Descriptor MajorityDescriptor(const std::uint8_t* packed, std::size_t n) {
  Descriptor d{};
  if (n == 0) return d;
  std::vector<std::uint32_t> counts(256, 0);
  std::vector<std::uint8_t> labels(n, 0);
  train_internal::KernelsFor(SimdLevel::kBest)
      .accumulate_bits(packed, n, labels.data(), 1, counts.data());
  for (int i = 0; i < 256; ++i) {
    if (counts[i] >= n / 2 + n % 2) d[i / 8] |= static_cast<std::uint8_t>(1u << (7 - i % 8));
  }
  return d;
}

Descriptor BinarizeCentroid(const float* centroid) {
  Descriptor d{};
  for (int i = 0; i < 256; ++i) {
    if (centroid[i] >= 0.5f) d[i / 8] |= static_cast<std::uint8_t>(1u << (7 - i % 8));
  }
  return d;
}

std::size_t PeakResidentBytes() {
  struct rusage usage {};
  getrusage(RUSAGE_SELF, &usage);
  return static_cast<std::size_t>(usage.ru_maxrss) * 1024;
}

namespace {

double ProcessCpuSeconds() {
  struct rusage usage {};
  getrusage(RUSAGE_SELF, &usage);
  return static_cast<double>(usage.ru_utime.tv_sec + usage.ru_stime.tv_sec) +
         1e-6 * static_cast<double>(usage.ru_utime.tv_usec + usage.ru_stime.tv_usec);
}

// Throws Error unless the set is non-empty, whole descriptors, at most 2^32 of
// them, with image offsets rising from 0 to its size.
void CheckTrainingSet(const TrainingSet& data) {
  if (data.descriptors.size() % kDescriptorBytes != 0) {
    throw Error(ErrorCode::kInvalidArgument, "TrainingSet.descriptors: size " +
                                                 std::to_string(data.descriptors.size()) +
                                                 " is not a multiple of 32");
  }
  if (data.size() == 0) {
    throw Error(ErrorCode::kInvalidArgument, "TrainingSet holds no descriptors");
  }
  if (data.size() > std::numeric_limits<std::uint32_t>::max()) {
    throw Error(ErrorCode::kResourceExhausted, "TrainingSet holds more than 2^32 descriptors");
  }
  const auto& offsets = data.image_offsets;
  if (offsets.size() < 2 || offsets.front() != 0 || offsets.back() != data.size() ||
      !std::is_sorted(offsets.begin(), offsets.end())) {
    throw Error(ErrorCode::kInvalidArgument,
                "TrainingSet.image_offsets must rise from 0 to the number of descriptors (" +
                    std::to_string(data.size()) + ")");
  }
}

// The nodes of one level that get children, and how.
struct LevelPlan {
  std::vector<std::size_t> shared;          // Clustered by all threads together, in id order.
  std::vector<std::size_t> single;          // Clustered one per thread, largest first.
  std::vector<std::size_t> per_descriptor;  // At most k members: one child per descriptor.
};

// Builds one vocabulary from a checked set and checked options.
// TrainVocabulary runs its phases in order, each using what the earlier ones
// left in the members.
class VocabularyBuilder {
 public:
  VocabularyBuilder(TrainingSet data, const TrainOptions& options, const TrainCallbacks& callbacks)
      : options_(options),
        kernels_(train_internal::KernelsFor(options.simd)),
        data_(std::move(data)),
        n_(data_.size()),
        monitor_(callbacks, n_ * static_cast<std::size_t>(options.L)),
        cpu_start_(ProcessCpuSeconds()),
        pool_(options.threads) {
    result_.stats.descriptors = n_;
    result_.stats.images = data_.num_images();
  }

  // Clusters the tree level by level down to depth L, reordering the work
  // arrays so that each node's members are contiguous.
  void ClusterTree() {
    work_ = data_.descriptors.data();
    order_.resize(n_);
    for (std::size_t i = 0; i < n_; ++i) order_[i] = static_cast<std::uint32_t>(i);
    labels_.resize(n_);
    prev_labels_.resize(n_);
    distances_.resize(n_);
    nodes_.resize(1);
    nodes_[0].end = static_cast<std::uint32_t>(n_);
    nodes_[0].key = Mix(options_.seed ^ 0x6862726276ull);
    std::size_t level_begin = 0;
    for (int depth = 0; depth < options_.L; ++depth) {
      const std::size_t level_end = nodes_.size();
      ClusterLevel(depth, level_begin, level_end);
      level_begin = level_end;
      if (level_begin == nodes_.size()) break;
    }
    labels_ = {};
    prev_labels_ = {};
  }

  // Gives the nodes DBoW2's ids (core/dbow2_order.h); a node's children are
  // contiguous in nodes_, in sibling order.
  void NumberNodes() {
    std::vector<std::uint32_t> parent(nodes_.size(), 0);
    for (std::size_t i = 1; i < nodes_.size(); ++i) parent[i] = nodes_[i].parent;
    new_id_ = Dbow2NodeIds(parent);
  }

  // Writes the tree as a TreeSpec in id order and numbers the words in
  // node-id order; ends the clustering stage.
  void MakeSpec() {
    spec_.k = options_.k;
    spec_.L = options_.L;
    spec_.scoring = options_.scoring;
    spec_.weighting = options_.weighting;
    spec_.nodes.resize(nodes_.size() - 1);
    for (std::size_t id = 1; id < nodes_.size(); ++id) {
      NodeRecord& record = spec_.nodes[new_id_[id] - 1];
      record.id = new_id_[id];
      record.parent = new_id_[nodes_[id].parent];
      record.descriptor = nodes_[id].descriptor;
      record.is_leaf = nodes_[id].num_children == 0;
    }
    // The build node of each id.
    std::vector<std::uint32_t> build_of_id(nodes_.size(), 0);
    for (std::size_t id = 1; id < nodes_.size(); ++id)
      build_of_id[new_id_[id]] = static_cast<std::uint32_t>(id);
    word_of_build_.assign(nodes_.size(), 0);
    for (NodeRecord& record : spec_.nodes) {
      if (!record.is_leaf) continue;
      record.word = words_;
      word_of_build_[build_of_id[record.id]] = words_;
      word_record_.push_back(record.id - 1);
      ++words_;
    }
    result_.stats.clustering_seconds = monitor_.Seconds();
    result_.stats.clustering_cpu_seconds = ProcessCpuSeconds() - cpu_start_;
    result_.stats.nodes = nodes_.size();
    result_.stats.words = words_;
  }

  // The word each descriptor was trained in (work order); drops the build
  // tree.
  void FindTrainingWords() {
    monitor_.SetStage("weighting");
    train_word_work_.resize(n_);
    for (std::size_t id = 1; id < nodes_.size(); ++id) {
      if (nodes_[id].num_children != 0) continue;
      for (std::size_t i = nodes_[id].begin; i < nodes_[id].end; ++i) {
        train_word_work_[i] = word_of_build_[id];
      }
    }
    nodes_ = {};
  }

  // The query-time word of every training descriptor (work order), and the
  // distortion and train/query mismatch they give.
  void QuantizeTrainingSet() {
    VocabularyPtr unweighted = Vocabulary::FromSpec(spec_, "trained tree");
    std::vector<WordId>& query_work = distances_;  // Reused: same size, no longer needed.
    ForChunks(&pool_, n_, [&](std::size_t, std::size_t begin, std::size_t end) {
      unweighted->Quantize(work_ + begin * 32, end - begin, query_work.data() + begin);
      monitor_.Tick();
    });
    unweighted.reset();
    std::vector<std::uint64_t> distortion(ChunkCount(n_), 0);
    std::vector<std::size_t> mismatched(ChunkCount(n_), 0);
    ForChunks(&pool_, n_, [&](std::size_t c, std::size_t begin, std::size_t end) {
      std::uint64_t d = 0;
      std::size_t mm = 0;
      for (std::size_t i = begin; i < end; ++i) {
        d += static_cast<std::uint64_t>(HammingDistance(
            work_ + i * 32, spec_.nodes[word_record_[query_work[i]]].descriptor.data()));
        mm += query_work[i] != train_word_work_[i];
      }
      distortion[c] = d;
      mismatched[c] = mm;
    });
    std::uint64_t distortion_sum = 0;
    for (std::size_t c = 0; c < distortion.size(); ++c) {
      distortion_sum += distortion[c];
      result_.stats.mismatched += mismatched[c];
    }
    result_.stats.mean_distortion = static_cast<double>(distortion_sum) / static_cast<double>(n_);
  }

  // Puts the query-time and (when recorded) training words in input order;
  // drops the work arrays.
  void RestoreInputOrder() {
    if (options_.record_training_words) result_.training_words.assign(n_, 0);
    query_words_.resize(n_);
    for (std::size_t i = 0; i < n_; ++i) {
      query_words_[order_[i]] = distances_[i];
      if (options_.record_training_words) result_.training_words[order_[i]] = train_word_work_[i];
    }
    train_word_work_ = {};
    order_ = {};
    distances_ = {};
    data_.descriptors = {};
    work_ = nullptr;
  }

  // Weights the words, idf = ln(N / N_i) over the images reaching each word at
  // query time, and counts the dead and zero-weight words.
  void SetWeights() {
    std::vector<std::uint32_t> images_with_word(words_, 0);
    std::vector<std::uint32_t> descriptors_in_word(words_, 0);
    std::vector<std::uint32_t> last_image(words_, std::numeric_limits<std::uint32_t>::max());
    for (std::size_t image = 0; image + 1 < data_.image_offsets.size(); ++image) {
      for (std::size_t i = data_.image_offsets[image]; i < data_.image_offsets[image + 1]; ++i) {
        const WordId w = query_words_[i];
        ++descriptors_in_word[w];
        if (last_image[w] != image) {
          last_image[w] = static_cast<std::uint32_t>(image);
          ++images_with_word[w];
        }
      }
    }
    const double images = static_cast<double>(data_.num_images());
    const bool idf =
        options_.weighting == WeightingType::kTfIdf || options_.weighting == WeightingType::kIdf;
    for (NodeRecord& record : spec_.nodes) {
      if (!record.is_leaf) continue;
      if (!idf) {
        record.weight = 1.0;
      } else if (images_with_word[record.word] > 0) {
        record.weight = std::log(images / images_with_word[record.word]);
      }
    }
    for (WordId w = 0; w < words_; ++w) result_.stats.dead_words += descriptors_in_word[w] == 0;
    for (const NodeRecord& record : spec_.nodes) {
      result_.stats.zero_weight_words += record.is_leaf && record.weight == 0;
    }
  }

  // The weighted vocabulary, with the timings and the final progress report.
  TrainResult Finish() {
    result_.vocabulary = Vocabulary::FromSpec(spec_, "trained tree");
    result_.stats.weighting_seconds = monitor_.Seconds() - result_.stats.clustering_seconds;
    result_.stats.total_seconds = monitor_.Seconds();
    result_.stats.peak_rss_bytes = PeakResidentBytes();
    monitor_.ForceReport();
    return std::move(result_);
  }

 private:
  std::size_t Members(std::size_t id) const { return nodes_[id].end - nodes_[id].begin; }

  // Creates the children of the nodes [level_begin, level_end) at depth
  // `depth`.
  void ClusterLevel(int depth, std::size_t level_begin, std::size_t level_end) {
    monitor_.SetLevel(depth + 1);
    const LevelPlan plan = PlanLevel(depth, level_begin, level_end);
    std::vector<Split> splits(level_end - level_begin);
    // Large nodes with every thread inside the node, then the others one node
    // per thread. Either way a node's result is the same.
    for (std::size_t id : plan.shared) splits[id - level_begin] = ClusterNode(id, &pool_);
    pool_.For(plan.single.size(), [&](std::size_t i) {
      splits[plan.single[i] - level_begin] = ClusterNode(plan.single[i], nullptr);
    });
    for (std::size_t id : plan.per_descriptor) {
      splits[id - level_begin] = SplitPerDescriptor(id);
    }
    AddChildren(level_begin, level_end, &splits);
    monitor_.SetNodes(nodes_.size());
  }

  // Which nodes of a level get children, and how.
  LevelPlan PlanLevel(int depth, std::size_t level_begin, std::size_t level_end) const {
    const bool consistent = options_.clusterer == Clusterer::kConsistent;
    std::vector<std::size_t> clustered;
    LevelPlan plan;
    for (std::size_t id = level_begin; id < level_end; ++id) {
      const std::size_t m = Members(id);
      if (depth > 0 && m <= 1) continue;
      if (m == 0) continue;
      if (consistent && m > 1 && AllIdentical(work_ + nodes_[id].begin * 32, m)) {
        if (depth > 0) continue;
      }
      if (m <= static_cast<std::size_t>(options_.k)) {
        plan.per_descriptor.push_back(id);
      } else {
        clustered.push_back(id);
      }
    }
    const std::size_t level_members = nodes_[level_end - 1].end - nodes_[level_begin].begin;
    for (std::size_t id : clustered) {
      const std::size_t m = Members(id);
      if (pool_.size() > 1 && m >= kSharedNodeMin &&
          m * 4 * static_cast<std::size_t>(pool_.size()) > level_members) {
        plan.shared.push_back(id);
      } else {
        plan.single.push_back(id);
      }
    }
    std::sort(plan.single.begin(), plan.single.end(), [&](std::size_t a, std::size_t b) {
      const std::size_t ma = Members(a), mb = Members(b);
      return ma != mb ? ma > mb : a < b;
    });
    return plan;
  }

  // Clusters one node, on `inner` when given.
  Split ClusterNode(std::size_t id, ThreadPool* inner) {
    const BuildNode& node = nodes_[id];
    NodeData nd;
    nd.x = work_ + node.begin * 32;
    nd.m = node.end - node.begin;
    nd.labels = labels_.data() + node.begin;
    nd.prev_labels = prev_labels_.data() + node.begin;
    nd.distances = distances_.data() + node.begin;
    nd.key = node.key;
    NodeClusterer clusterer(options_, kernels_, &monitor_, inner);
    Split split = clusterer.Cluster(nd);
    monitor_.Tick(nd.m);
    return split;
  }

  // One child per descriptor of a node of at most k members (kConsistent: per
  // distinct descriptor).
  Split SplitPerDescriptor(std::size_t id) {
    const bool consistent = options_.clusterer == Clusterer::kConsistent;
    const BuildNode& node = nodes_[id];
    Split split;
    const std::size_t m = node.end - node.begin;
    for (std::size_t i = 0; i < m; ++i) {
      const std::uint8_t* x = work_ + (node.begin + i) * 32;
      std::size_t label = split.children.size();
      if (consistent) {
        for (std::size_t c = 0; c < split.children.size(); ++c) {
          if (std::memcmp(split.children[c].data(), x, 32) == 0) label = c;
        }
      }
      if (label == split.children.size()) {
        split.children.emplace_back();
        std::memcpy(split.children.back().data(), x, 32);
        split.sizes.push_back(0);
      }
      ++split.sizes[label];
      labels_[node.begin + i] = static_cast<std::uint8_t>(label);
    }
    monitor_.Tick(m);
    return split;
  }

  // Appends the children of the level's nodes, in parent order then child
  // order, each parent's members partitioned by child.
  void AddChildren(std::size_t level_begin, std::size_t level_end, std::vector<Split>* splits) {
    for (std::size_t id = level_begin; id < level_end; ++id) {
      Split& split = (*splits)[id - level_begin];
      if (split.children.empty()) continue;
      BuildNode& parent = nodes_[id];
      PartitionByLabel(work_, order_.data(), labels_.data(), parent.begin, split.sizes);
      parent.first_child = static_cast<std::uint32_t>(nodes_.size());
      parent.num_children = static_cast<std::uint32_t>(split.children.size());
      std::size_t position = parent.begin;
      const std::uint64_t parent_key = parent.key;
      for (std::size_t c = 0; c < split.children.size(); ++c) {
        BuildNode child;
        child.parent = static_cast<std::uint32_t>(id);
        child.begin = static_cast<std::uint32_t>(position);
        position += split.sizes[c];
        child.end = static_cast<std::uint32_t>(position);
        child.key = Mix(parent_key + 0x632BE59BD9B4E019ull * (c + 1));
        child.descriptor = split.children[c];
        nodes_.push_back(child);
      }
      split = Split();
    }
  }

  const TrainOptions& options_;
  const TrainKernels& kernels_;
  TrainingSet data_;
  const std::size_t n_;
  Monitor monitor_;
  const double cpu_start_;
  ThreadPool pool_;
  TrainResult result_;
  // Work arrays: the descriptors reordered so that each node's members are
  // contiguous, the input index of each, and per-descriptor scratch.
  std::uint8_t* work_ = nullptr;
  std::vector<std::uint32_t> order_;
  std::vector<std::uint8_t> labels_;
  std::vector<std::uint8_t> prev_labels_;
  std::vector<std::uint32_t> distances_;
  // The tree under construction. A deque grows without copying, so it never
  // needs twice its size.
  std::deque<BuildNode> nodes_;
  std::vector<std::uint32_t> new_id_;  // DBoW2 id of each build node.
  TreeSpec spec_;
  std::vector<WordId> word_of_build_;       // Word of each leaf build node.
  std::vector<std::uint32_t> word_record_;  // Index in spec_.nodes of each word.
  WordId words_ = 0;
  std::vector<WordId> train_word_work_;  // Training word of each descriptor, work order.
  std::vector<WordId> query_words_;      // Query-time word of each descriptor, input order.
};

}  // namespace

TrainResult TrainVocabulary(TrainingSet data, const TrainOptions& options,
                            const TrainCallbacks& callbacks) {
  options.Check();
  CheckTrainingSet(data);
  VocabularyBuilder builder(std::move(data), options, callbacks);
  builder.ClusterTree();
  builder.NumberNodes();
  builder.MakeSpec();
  builder.FindTrainingWords();
  builder.QuantizeTrainingSet();
  builder.RestoreInputOrder();
  builder.SetWeights();
  return builder.Finish();
}

}  // namespace hbrb
