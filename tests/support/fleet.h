// A fleet on loopback for the fleet tests and benchmarks: hbrb_server
// processes on fixed ports (so one can be killed and started again where
// the proxy expects it) and nginx in front of them, configured by
// deploy/nginx/render_config.sh in a folder of its own.
#pragma once

#include <arpa/inet.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

#include <chrono>
#include <csignal>
#include <filesystem>
#include <memory>
#include <regex>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

#include "child_process.h"
#include "test_support.h"

namespace hbrb::testing {

// A loopback port free now (bound and released: another process could take
// it before it is used, which the callers' start-up checks report): any
// (`wanted` 0) or `wanted`; 0 when none is.
inline int FreeLoopbackPort(int wanted = 0) {
  const int fd = socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in address{};
  address.sin_family = AF_INET;
  address.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  address.sin_port = htons(static_cast<std::uint16_t>(wanted));
  socklen_t length = sizeof(address);
  // As a server binds: a port whose last connections linger in TIME_WAIT is
  // free.
  const int yes = 1;
  if (fd >= 0 && wanted != 0) setsockopt(fd, SOL_SOCKET, SO_REUSEADDR, &yes, sizeof(yes));
  const bool bound = fd >= 0 &&
                     bind(fd, reinterpret_cast<sockaddr*>(&address), sizeof(address)) == 0 &&
                     getsockname(fd, reinterpret_cast<sockaddr*>(&address), &length) == 0;
  if (fd >= 0) close(fd);
  return bound ? ntohs(address.sin_port) : 0;
}

// Does a TCP connection to 127.0.0.1:`port` succeed?
inline bool Accepts(int port) {
  const int fd = socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in address{};
  address.sin_family = AF_INET;
  address.sin_port = htons(static_cast<std::uint16_t>(port));
  address.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  const bool connected =
      fd >= 0 && connect(fd, reinterpret_cast<sockaddr*>(&address), sizeof(address)) == 0;
  if (fd >= 0) close(fd);
  return connected;
}

// The body of GET `path` from 127.0.0.1:`port` (HTTP/1.0), "" on failure.
inline std::string HttpGet(int port, const std::string& path) {
  const int fd = socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in address{};
  address.sin_family = AF_INET;
  address.sin_port = htons(static_cast<std::uint16_t>(port));
  address.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  std::string response;
  if (fd >= 0 && connect(fd, reinterpret_cast<sockaddr*>(&address), sizeof(address)) == 0) {
    const std::string request = "GET " + path + " HTTP/1.0\r\nHost: 127.0.0.1\r\n\r\n";
    if (write(fd, request.data(), request.size()) == static_cast<ssize_t>(request.size())) {
      char buffer[65536];
      ssize_t n;
      while ((n = read(fd, buffer, sizeof(buffer))) > 0) response.append(buffer, n);
    }
  }
  if (fd >= 0) close(fd);
  const std::size_t body = response.find("\r\n\r\n");
  return body == std::string::npos ? std::string() : response.substr(body + 4);
}

// The value of one series (`series` exactly as exposed, labels included) in
// a Prometheus text scrape; -1 when absent.
inline double MetricValue(const std::string& scrape, const std::string& series) {
  std::size_t at = 0;
  while ((at = scrape.find(series + " ", at)) != std::string::npos) {
    if (at == 0 || scrape[at - 1] == '\n') return std::stod(scrape.substr(at + series.size() + 1));
    at += series.size();
  }
  return -1;
}

// One hbrb_server of the fleet: a data folder and, once started, a fixed
// port (the kernel's pick at the first start, so no two servers of a test
// share one), killed and started again at will. Its access log is off (nothing reads
// the output pipe past start-up); its metrics are on a port of its own.
// Start() reads the info-level start-up lines: `extra` must not lower the
// log level below info.
class FleetServer {
 public:
  FleetServer(std::string vocabulary, std::filesystem::path data_dir,
              std::vector<std::string> extra = {})
      : vocabulary_(std::move(vocabulary)),
        data_dir_(std::move(data_dir)),
        extra_(std::move(extra)) {}

  // Starts the server; throws unless it comes up on its port (any free one
  // the first time).
  void Start() {
    std::vector<std::string> args = {ProgramPath("hbrb_server"),
                                     "--vocab",
                                     vocabulary_,
                                     "--listen",
                                     address(),
                                     "--data-dir",
                                     data_dir_.string(),
                                     "--access-log",
                                     "off",
                                     "--metrics-listen",
                                     "127.0.0.1:0"};
    args.insert(args.end(), extra_.begin(), extra_.end());
    process_ = std::make_unique<ChildProcess>(args);
    const std::string metrics = process_->ReadUntil("metrics on 127.0.0.1:", " ");
    const std::string port = process_->ReadUntil("(port ", ")");
    if (metrics.empty() || port.empty() || (port_ != 0 && port != std::to_string(port_))) {
      throw std::runtime_error("hbrb_server did not start on " + address() + ":\n" +
                               process_->log());
    }
    port_ = std::stoi(port);
    metrics_port_ = std::stoi(metrics);
  }
  // SIGKILL: nothing is flushed or compacted.
  void Kill() {
    process_->Signal(SIGKILL);
    process_->Wait();
    process_.reset();
  }
  // SIGTERM (the server compacts its databases); the exit status.
  int Stop() {
    process_->Signal(SIGTERM);
    const int status = process_->Wait();
    process_.reset();
    return status;
  }
  bool running() const { return process_ != nullptr; }
  int port() const { return port_; }
  std::string address() const { return "127.0.0.1:" + std::to_string(port_); }
  const std::filesystem::path& data_dir() const { return data_dir_; }
  // One series of the server's metrics (-1 when absent or not running).
  double Metric(const std::string& series) const {
    return running() ? MetricValue(HttpGet(metrics_port_, "/metrics"), series) : -1;
  }

 private:
  std::string vocabulary_;
  std::filesystem::path data_dir_;
  std::vector<std::string> extra_;
  int port_ = 0;
  int metrics_port_ = 0;
  std::unique_ptr<ChildProcess> process_;
};

// nginx as the fleet's router, in a folder of its own (configuration, pid,
// logs, temporary files), configured by deploy/nginx/render_config.sh.
class FleetRouter {
 public:
  static std::string Binary() {
    for (const char* candidate : {"/usr/sbin/nginx", "/usr/bin/nginx"}) {
      if (access(candidate, X_OK) == 0) return candidate;
    }
    return "";
  }

  explicit FleetRouter(std::filesystem::path dir) : dir_(std::move(dir)) {
    // Workers of an nginx started by root run as another user: they must
    // reach the folder.
    std::filesystem::permissions(
        dir_, std::filesystem::perms::owner_all | std::filesystem::perms::group_read |
                  std::filesystem::perms::group_exec | std::filesystem::perms::others_read |
                  std::filesystem::perms::others_exec);
  }
  ~FleetRouter() {
    if (process_) Stop();
  }

  // Renders the configuration for these servers and (re)starts nginx on it:
  // on the ports of the last start while they are free, on new ones when
  // another process took one (nginx then fails to bind and exits).
  void Start(const std::vector<std::string>& replicas, const std::vector<std::string>& shards) {
    if (process_) Stop();
    std::string failures;
    for (int attempt = 0; attempt < 5; ++attempt) {
      if (attempt > 0 || !PortsFree(shards.size())) PickPorts(shards.size());
      if (TryStart(replicas, shards)) return;
      failures += "attempt " + std::to_string(attempt + 1) + ":\n" + ErrorLog();
    }
    throw std::runtime_error("nginx did not start:\n" + failures);
  }
  void Stop() {
    process_->Signal(SIGTERM);
    process_->Wait();
    process_.reset();
  }
  std::string address() const { return "127.0.0.1:" + std::to_string(port_); }
  // The route that reaches shard `i` alone.
  std::string shard_address(std::size_t i) const {
    return "127.0.0.1:" + std::to_string(shard_port_base_ + static_cast<int>(i));
  }
  std::vector<std::string> shard_addresses() const {
    std::vector<std::string> addresses;
    for (std::size_t i = 0; i < shards_; ++i) addresses.push_back(shard_address(i));
    return addresses;
  }
  std::string ErrorLog() const { return ReadLog("error.log"); }
  // A line per call: its path, status, x-hbrb-database and the server that
  // answered it.
  std::string AccessLog() const { return ReadLog("access.log"); }

 private:
  // The router's port and the shard routes' consecutive ports, all free now
  // (the servers are already up, so none is one of theirs).
  bool PortsFree(std::size_t shards) const {
    if (port_ == 0 || shard_port_base_ == 0) return false;
    if (FreeLoopbackPort(port_) != port_) return false;
    for (std::size_t i = 0; i < shards; ++i) {
      const int port = shard_port_base_ + static_cast<int>(i);
      if (port == port_ || FreeLoopbackPort(port) != port) return false;
    }
    return true;
  }
  void PickPorts(std::size_t shards) {
    for (int tries = 0; tries < 100; ++tries) {
      port_ = FreeLoopbackPort();
      shard_port_base_ = FreeLoopbackPort();
      if (port_ != 0 && shard_port_base_ != 0 &&
          shard_port_base_ + static_cast<int>(shards) <= 65535 && PortsFree(shards)) {
        return;
      }
    }
    throw std::runtime_error("no free loopback ports for nginx");
  }

  // Starts nginx; whether it came up on every port. nginx writes its pid
  // file once every listening socket is bound: a port that merely accepts
  // could be another process's.
  bool TryStart(const std::vector<std::string>& replicas, const std::vector<std::string>& shards) {
    std::vector<std::string> render = {"/bin/sh",
                                       (SourceDir() / "deploy/nginx/render_config.sh").string(),
                                       "--listen",
                                       address(),
                                       "--shard-ports",
                                       std::to_string(shard_port_base_),
                                       "--prefix",
                                       dir_.string(),
                                       "--worker-processes",
                                       "1"};
    for (const std::string& replica : replicas) {
      render.push_back("--replica");
      render.push_back(replica);
    }
    for (const std::string& shard : shards) {
      render.push_back("--shard");
      render.push_back(shard);
    }
    const CommandResult rendered = RunCommand(render, /*with_stderr=*/false);
    if (rendered.exit_code != 0) throw std::runtime_error("render_config.sh failed");
    const std::filesystem::path config = dir_ / "nginx.conf";
    {
      FILE* file = std::fopen(config.c_str(), "w");
      std::fwrite(rendered.output.data(), 1, rendered.output.size(), file);
      std::fclose(file);
    }
    const std::filesystem::path pid_file = dir_ / "nginx.pid";
    std::filesystem::remove(pid_file);
    process_ = std::make_unique<ChildProcess>(std::vector<std::string>{
        Binary(), "-p", dir_.string(), "-c", config.string(), "-g", "daemon off;"});
    // nginx retries a busy port for 2.5 s before it gives up.
    for (int i = 0; i < 800 && !std::filesystem::exists(pid_file); ++i) {
      if (process_->Exited()) break;
      std::this_thread::sleep_for(std::chrono::milliseconds(25));
    }
    if (!std::filesystem::exists(pid_file)) {
      Stop();
      return false;
    }
    shards_ = shards.size();
    // The pid file follows the binds, so this returns at the first look; it
    // stays as a check of the order, which nginx does not document.
    for (int i = 0; i < 400 && !Accepts(port_); ++i) {
      std::this_thread::sleep_for(std::chrono::milliseconds(25));
    }
    return true;
  }

  std::string ReadLog(const char* name) const {
    std::error_code error;
    const auto bytes = std::filesystem::file_size(dir_ / name, error);
    std::string text(error ? 0 : bytes, '\0');
    if (FILE* file = std::fopen((dir_ / name).c_str(), "r")) {
      text.resize(std::fread(text.data(), 1, text.size(), file));
      std::fclose(file);
    }
    return text;
  }

  std::filesystem::path dir_;
  int port_ = 0;
  int shard_port_base_ = 0;
  std::size_t shards_ = 0;
  std::unique_ptr<ChildProcess> process_;
};

}  // namespace hbrb::testing
