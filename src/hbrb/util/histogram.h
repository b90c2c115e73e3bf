// A histogram over fixed bucket bounds that many threads record into without
// a lock: the call latencies, fdatasync latencies and group-commit batch sizes
// the server exposes as Prometheus histograms.
#pragma once

#include <algorithm>
#include <array>
#include <atomic>
#include <cstddef>
#include <cstdint>

namespace hbrb {

// kBounds: an array of static storage (e.g. an inline constexpr std::array)
// holding the buckets' upper bounds, increasing; one more bucket holds every
// value above the last bound (+Inf). Values are in the bounds' unit.
template <const auto& kBounds>
class AtomicHistogram {
 public:
  static constexpr std::size_t kBuckets = kBounds.size() + 1;

  // What a histogram held at one moment. Buckets are not cumulative; count is
  // their sum, so that it equals the +Inf bucket even while values are being
  // recorded.
  struct Snapshot {
    std::array<std::uint64_t, kBuckets> buckets{};
    std::uint64_t count = 0;
    double sum = 0;
  };

  // Thread-safe and lock-free: two relaxed atomic additions. A value lands in
  // the first bucket whose bound is >= it (Prometheus' `le`).
  void Record(double value) {
    const auto bucket = static_cast<std::size_t>(
        std::lower_bound(kBounds.begin(), kBounds.end(), value) - kBounds.begin());
    buckets_[bucket].fetch_add(1, std::memory_order_relaxed);
    sum_.fetch_add(value, std::memory_order_relaxed);
  }

  Snapshot Read() const {
    Snapshot result;
    for (std::size_t b = 0; b < kBuckets; ++b) {
      result.buckets[b] = buckets_[b].load(std::memory_order_relaxed);
      result.count += result.buckets[b];
    }
    result.sum = sum_.load(std::memory_order_relaxed);
    return result;
  }

 private:
  std::array<std::atomic<std::uint64_t>, kBuckets> buckets_{};
  std::atomic<double> sum_{0};
};

}  // namespace hbrb
