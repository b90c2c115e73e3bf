#include "hbrb/server/metrics.h"

#include <httplib.h>
#include <sys/socket.h>

#include <charconv>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <mutex>
#include <thread>
#include <tuple>

#include "hbrb/util/error.h"

namespace hbrb::server {

CallCounters::MethodSeries& CallCounters::Find(std::string_view method) {
  {
    std::shared_lock lock(mutex_);
    const auto found = methods_.find(method);
    if (found != methods_.end()) return *found->second;
  }
  std::unique_lock lock(mutex_);
  auto& slot = methods_[std::string(method)];
  if (slot == nullptr) slot = std::make_unique<MethodSeries>();
  return *slot;
}

void CallCounters::Record(std::string_view method, grpc::StatusCode code, std::uint64_t nanos) {
  int number = static_cast<int>(code);
  if (number < 0 || number >= kCodes) number = static_cast<int>(grpc::StatusCode::UNKNOWN);
  Find(method).codes[static_cast<std::size_t>(number)].Record(static_cast<double>(nanos) * 1e-9);
}

std::vector<CallCounters::Series> CallCounters::Snapshot() const {
  std::vector<Series> result;
  std::shared_lock lock(mutex_);
  for (const auto& [method, series] : methods_) {
    for (int code = 0; code < kCodes; ++code) {
      Series s;
      s.method = method;
      s.code = static_cast<grpc::StatusCode>(code);
      s.seconds = series->codes[static_cast<std::size_t>(code)].Read();
      if (s.seconds.count > 0) result.push_back(std::move(s));
    }
  }
  return result;
}

namespace {

void AppendEscaped(std::string_view value, std::string* out) {
  for (char c : value) {
    if (c == '\\') {
      *out += "\\\\";
    } else if (c == '"') {
      *out += "\\\"";
    } else if (c == '\n') {
      *out += "\\n";
    } else {
      *out += c;
    }
  }
}

void AppendNumber(double value, std::string* out) {
  if (std::isinf(value)) {
    *out += value > 0 ? "+Inf" : "-Inf";
    return;
  }
  if (std::isnan(value)) {
    *out += "NaN";
    return;
  }
  // The shortest text that reads back as the same double (counts: integers).
  char buffer[32];
  const auto written = std::to_chars(buffer, buffer + sizeof(buffer), value);
  out->append(buffer, written.ptr);
}

}  // namespace

void PrometheusText::Family(std::string_view name, std::string_view type, std::string_view help) {
  text_ += "# HELP ";
  text_ += name;
  text_ += ' ';
  text_ += help;
  text_ += "\n# TYPE ";
  text_ += name;
  text_ += ' ';
  text_ += type;
  text_ += '\n';
}

void PrometheusText::Sample(std::string_view name, const Labels& labels, double value) {
  text_ += name;
  if (!labels.empty()) {
    text_ += '{';
    for (std::size_t i = 0; i < labels.size(); ++i) {
      if (i > 0) text_ += ',';
      text_ += labels[i].first;
      text_ += "=\"";
      AppendEscaped(labels[i].second, &text_);
      text_ += '"';
    }
    text_ += '}';
  }
  text_ += ' ';
  AppendNumber(value, &text_);
  text_ += '\n';
}

void PrometheusText::HistogramLines(std::string_view name, const Labels& labels,
                                    const double* bounds, const std::uint64_t* buckets,
                                    std::size_t bound_count, double sum) {
  const std::string bucket_name = std::string(name) + "_bucket";
  Labels with_le = labels;
  with_le.emplace_back("le", "");
  std::uint64_t cumulative = 0;
  for (std::size_t b = 0; b <= bound_count; ++b) {
    cumulative += buckets[b];
    if (b < bound_count) {
      char bound[32];
      std::snprintf(bound, sizeof(bound), "%g", bounds[b]);
      with_le.back().second = bound;
    } else {
      with_le.back().second = "+Inf";
    }
    Sample(bucket_name, with_le, static_cast<double>(cumulative));
  }
  Sample(std::string(name) + "_sum", labels, sum);
  Sample(std::string(name) + "_count", labels, static_cast<double>(cumulative));
}

void WriteCallMetrics(const CallCounters& calls, PrometheusText* out) {
  const std::vector<CallCounters::Series> series = calls.Snapshot();
  out->Family("hbrb_calls_total", "counter", "Calls finished, by method and gRPC status code.");
  for (const auto& s : series) {
    out->Sample("hbrb_calls_total", {{"method", s.method}, {"code", StatusCodeName(s.code)}},
                static_cast<double>(s.seconds.count));
  }
  out->Family("hbrb_call_seconds", "histogram",
              "Time from a call's start to its status, by method and gRPC status code.");
  for (const auto& s : series) {
    out->Histogram<kCallSecondsBounds>(
        "hbrb_call_seconds", {{"method", s.method}, {"code", StatusCodeName(s.code)}}, s.seconds);
  }
}

std::pair<std::string, int> SplitHostPort(const std::string& listen, const char* flag) {
  const std::size_t colon = listen.rfind(':');
  if (colon == std::string::npos || colon == 0 || colon + 1 == listen.size()) {
    throw Error(ErrorCode::kInvalidArgument,
                std::string(flag) + " " + listen + ": expected HOST:PORT (e.g. 127.0.0.1:9464)");
  }
  std::string host = listen.substr(0, colon);
  if (host.size() >= 2 && host.front() == '[' && host.back() == ']') {
    host = host.substr(1, host.size() - 2);
  }
  const std::string port_text = listen.substr(colon + 1);
  int port = 0;
  for (char c : port_text) {
    if (c < '0' || c > '9' || port > 65535) {
      port = -1;
      break;
    }
    port = port * 10 + (c - '0');
  }
  if (host.empty() || port < 0 || port > 65535) {
    throw Error(ErrorCode::kInvalidArgument,
                std::string(flag) + " " + listen + ": port '" + port_text + "' is not 0..65535");
  }
  return {host, port};
}

struct MetricsEndpoint::Impl {
  httplib::Server http;
  std::thread thread;
  std::atomic<bool> loop_ended{false};
};

MetricsEndpoint::MetricsEndpoint(const std::string& listen, std::function<std::string()> render)
    : impl_(std::make_unique<Impl>()) {
  int port = 0;
  std::tie(host_, port) = SplitHostPort(listen, "--metrics-listen");

  httplib::Server& http = impl_->http;
  // Two threads: a scrape is cheap, and a flood of connections must not
  // cost the gRPC server its threads.
  http.new_task_queue = [] { return new httplib::ThreadPool(2); };
  http.set_keep_alive_max_count(16);
  http.set_keep_alive_timeout(5);
  http.set_read_timeout(5, 0);
  http.set_write_timeout(5, 0);
  http.set_payload_max_length(4096);
  // Without SO_REUSEPORT (httplib's default): a second process cannot share
  // the port silently.
  http.set_socket_options([](int socket) {
    int yes = 1;
    ::setsockopt(socket, SOL_SOCKET, SO_REUSEADDR, &yes, sizeof(yes));
  });
  http.Get("/metrics",
           [render = std::move(render)](const httplib::Request&, httplib::Response& response) {
             response.set_content(render(), "text/plain; version=0.0.4; charset=utf-8");
           });
  http.set_error_handler([](const httplib::Request&, httplib::Response& response) {
    if (response.status == 404) {
      response.set_content("not found: the metrics are at /metrics\n", "text/plain");
    }
  });
  if (port == 0) {
    port_ = http.bind_to_any_port(host_);
  } else if (http.bind_to_port(host_, port)) {
    port_ = port;
  }
  if (port_ <= 0) {
    throw Error(ErrorCode::kIo, "--metrics-listen " + listen +
                                    ": cannot listen (address in use, or not an address of "
                                    "this machine?)");
  }
  impl_->thread = std::thread([impl = impl_.get()] {
    impl->http.listen_after_bind();
    impl->loop_ended = true;
  });
  // A stop() before the loop runs would be lost: wait until it runs.
  while (!impl_->http.is_running() && !impl_->loop_ended) {
    std::this_thread::sleep_for(std::chrono::milliseconds(1));
  }
}

MetricsEndpoint::~MetricsEndpoint() {
  impl_->http.stop();
  if (impl_->thread.joinable()) impl_->thread.join();
}

}  // namespace hbrb::server
