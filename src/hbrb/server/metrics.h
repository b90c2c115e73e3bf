// What the server tells about itself while it runs: counters and latency
// histograms of finished calls, per method and status, and the Prometheus text
// exposition (format 0.0.4) of those and of the server's state, served over
// HTTP by MetricsEndpoint.
#pragma once

#include <grpcpp/support/status.h>

#include <array>
#include <atomic>
#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <shared_mutex>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "hbrb/rpc/status_name.h"
#include "hbrb/util/histogram.h"

namespace hbrb::server {

using proto::StatusCodeName;

// Upper bounds (seconds) of the call latency histogram buckets; +Inf follows.
inline constexpr std::array<double, 16> kCallSecondsBounds = {
    0.0001, 0.00025, 0.0005, 0.001, 0.0025, 0.005, 0.01, 0.025,
    0.05,   0.1,     0.25,   0.5,   1,      2.5,   5,    10};

// Counts of finished calls and their latency histograms, per method and status
// code. Thread-safe; recording takes a shared lock and a few relaxed atomic
// increments (the method's series is created once, under the exclusive lock).
// Method names come from the handlers, so their number is bounded.
class CallCounters {
 public:
  static constexpr int kCodes = proto::kStatusCodes;  // grpc::StatusCode 0..16.
  using Histogram = AtomicHistogram<kCallSecondsBounds>;

  void Record(std::string_view method, grpc::StatusCode code, std::uint64_t nanos);

  // One (method, code) that has seen calls, in seconds.
  struct Series {
    std::string method;
    grpc::StatusCode code = grpc::StatusCode::OK;
    Histogram::Snapshot seconds;
  };
  // Every series with at least one call, by method then code.
  std::vector<Series> Snapshot() const;

 private:
  struct MethodSeries {
    std::array<Histogram, kCodes> codes;
  };
  MethodSeries& Find(std::string_view method);

  mutable std::shared_mutex mutex_;
  std::map<std::string, std::unique_ptr<MethodSeries>, std::less<>> methods_;
};

// Prometheus text exposition (0.0.4) written one metric family at a time.
class PrometheusText {
 public:
  using Labels = std::vector<std::pair<std::string, std::string>>;
  // Starts a family: its # HELP and # TYPE lines. `type`: counter, gauge,
  // histogram.
  void Family(std::string_view name, std::string_view type, std::string_view help);
  // One sample line; label values are escaped.
  void Sample(std::string_view name, const Labels& labels, double value);
  // One series of histogram `name` (its Family written before): cumulative
  // NAME_bucket lines with `labels` and le, NAME_sum and NAME_count.
  template <const auto& kBounds>
  void Histogram(std::string_view name, const Labels& labels,
                 const typename AtomicHistogram<kBounds>::Snapshot& snapshot) {
    HistogramLines(name, labels, kBounds.data(), snapshot.buckets.data(), kBounds.size(),
                   snapshot.sum);
  }
  const std::string& text() const { return text_; }

 private:
  // `buckets`: bound_count + 1 counts, not cumulative, the last for +Inf.
  void HistogramLines(std::string_view name, const Labels& labels, const double* bounds,
                      const std::uint64_t* buckets, std::size_t bound_count, double sum);
  std::string text_;
};

// Appends the call counters as hbrb_calls_total{method,code} and the
// histogram hbrb_call_seconds{method,code}.
void WriteCallMetrics(const CallCounters& calls, PrometheusText* out);

// Splits HOST:PORT ([::1]:PORT for IPv6; the brackets are dropped). Throws
// Error (kInvalidArgument) naming `flag` unless the host is non-empty and the
// port is 0..65535.
std::pair<std::string, int> SplitHostPort(const std::string& listen, const char* flag);

// An HTTP server answering GET /metrics with the text `render` returns (and
// 404 elsewhere), on its own threads. Binding happens in the constructor.
class MetricsEndpoint {
 public:
  // `listen` is HOST:PORT (port 0 picks a free one; [::1]:PORT for IPv6).
  // Throws Error (kInvalidArgument for a malformed address, kIo when it
  // cannot be bound).
  MetricsEndpoint(const std::string& listen, std::function<std::string()> render);
  ~MetricsEndpoint();  // Stops serving and joins the threads.
  MetricsEndpoint(const MetricsEndpoint&) = delete;
  MetricsEndpoint& operator=(const MetricsEndpoint&) = delete;

  int port() const { return port_; }
  const std::string& host() const { return host_; }

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
  std::string host_;
  int port_ = 0;
};

}  // namespace hbrb::server
