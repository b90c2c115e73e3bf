// Child processes for the tests that run the built programs: a process whose
// stdout and stderr are read through one pipe, a command run to completion,
// and an hbrb_server on a free loopback port.
#pragma once

#include <fcntl.h>
#include <signal.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cstdio>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include "test_support.h"

extern char** environ;

namespace hbrb::testing {

inline std::string ProgramPath(const std::string& name) {
  return (BinaryDir() / "bin" / name).string();
}

class ChildProcess {
 public:
  // With `with_stderr` false, stderr goes to /dev/null and the pipe carries
  // stdout alone.
  explicit ChildProcess(std::vector<std::string> args, bool with_stderr = true) {
    int fds[2];
    if (pipe(fds) != 0) throw std::runtime_error("pipe failed");
    posix_spawn_file_actions_t actions;
    posix_spawn_file_actions_init(&actions);
    posix_spawn_file_actions_adddup2(&actions, fds[1], 1);
    if (with_stderr) {
      posix_spawn_file_actions_adddup2(&actions, fds[1], 2);
    } else {
      posix_spawn_file_actions_addopen(&actions, 2, "/dev/null", O_WRONLY, 0);
    }
    posix_spawn_file_actions_addclose(&actions, fds[0]);
    std::vector<char*> argv;
    for (auto& arg : args) argv.push_back(arg.data());
    argv.push_back(nullptr);
    const int spawned = posix_spawn(&pid_, argv[0], &actions, nullptr, argv.data(), environ);
    posix_spawn_file_actions_destroy(&actions);
    close(fds[1]);
    if (spawned != 0) {
      close(fds[0]);
      pid_ = -1;
      throw std::runtime_error("cannot start " + args[0]);
    }
    output_ = fdopen(fds[0], "r");
  }
  ~ChildProcess() {
    if (pid_ > 0) {
      kill(pid_, SIGKILL);
      Wait();
    }
    if (output_ != nullptr) fclose(output_);
  }
  ChildProcess(const ChildProcess&) = delete;
  ChildProcess& operator=(const ChildProcess&) = delete;

  // Reads lines until one contains `prefix` followed by `suffix`; returns the
  // text between them, or "" at the end of the output.
  std::string ReadUntil(const std::string& prefix, const std::string& suffix) {
    char line[4096];
    while (fgets(line, sizeof(line), output_) != nullptr) {
      log_ += line;
      const std::string text = line;
      const std::size_t start = text.find(prefix);
      if (start == std::string::npos) continue;
      const std::size_t end = text.find(suffix, start + prefix.size());
      if (end != std::string::npos) {
        return text.substr(start + prefix.size(), end - start - prefix.size());
      }
    }
    return "";
  }
  // Reads to the end of the output; returns everything read.
  std::string RestOfOutput() {
    char buffer[4096];
    std::size_t n;
    while ((n = fread(buffer, 1, sizeof(buffer), output_)) > 0) log_.append(buffer, n);
    return log_;
  }
  // Signals the child while it has not been waited for (never pid -1, which
  // would signal every process of the user).
  void Signal(int signal) {
    if (pid_ > 0) kill(pid_, signal);
  }
  const std::string& log() const { return log_; }
  // The child's pid while it has not been waited for, else -1.
  pid_t pid() const { return pid_; }
  // Whether the child has exited (reaped now if so; Wait() then gives its
  // status).
  bool Exited() {
    if (pid_ <= 0) return true;
    int status = 0;
    if (waitpid(pid_, &status, WNOHANG) != pid_) return false;
    pid_ = -1;
    exit_code_ = WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
    return true;
  }
  // Waits for the exit; the exit status, or 128 + the signal. Once waited
  // for, the same status again.
  int Wait() {
    if (pid_ > 0) {
      int status = 0;
      waitpid(pid_, &status, 0);
      pid_ = -1;
      exit_code_ = WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
    }
    return exit_code_;
  }

 private:
  pid_t pid_ = -1;
  int exit_code_ = -1;
  FILE* output_ = nullptr;
  std::string log_;
};

struct CommandResult {
  int exit_code = -1;
  std::string output;  // stdout and stderr, interleaved.
};

// Runs a command to completion; `with_stderr` as for ChildProcess.
inline CommandResult RunCommand(std::vector<std::string> args, bool with_stderr = true) {
  ChildProcess process(std::move(args), with_stderr);
  std::string output = process.RestOfOutput();
  return {process.Wait(), output};
}

// hbrb_server serving `vocabulary` from `data_dir` on a free loopback port.
class ServerChild {
 public:
  ServerChild(const std::string& vocabulary, const std::string& data_dir,
              std::vector<std::string> extra = {})
      : process_(Arguments(vocabulary, data_dir, std::move(extra))) {
    port_ = process_.ReadUntil("(port ", ")");
  }
  bool started() const { return !port_.empty(); }
  std::string address() const { return "127.0.0.1:" + port_; }
  int port() const { return port_.empty() ? 0 : std::stoi(port_); }
  // SIGTERM, then the exit status.
  int Stop() {
    process_.Signal(SIGTERM);
    return process_.Wait();
  }
  ChildProcess& process() { return process_; }

 private:
  static std::vector<std::string> Arguments(const std::string& vocabulary,
                                            const std::string& data_dir,
                                            std::vector<std::string> extra) {
    std::vector<std::string> args = {ProgramPath("hbrb_server"), "--vocab", vocabulary, "--listen",
                                     "127.0.0.1:0", "--data-dir", data_dir,
                                     // Nothing reads the pipe once the server is up:
                                     // its lines would only be dropped.
                                     "--access-log", "off"};
    args.insert(args.end(), extra.begin(), extra.end());
    return args;
  }

  ChildProcess process_;
  std::string port_;
};

}  // namespace hbrb::testing
