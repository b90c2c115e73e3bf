// A C++11 program built against the installed hbrb package. It starts the
// installed hbrb_server on a loopback port the kernel picks, then uses what a
// DBoW2-based SLAM system uses: DBoW2-typed transforms (local file and remote
// server, which must agree), score(), size(), and the keyframe database.
//
// Usage: hbrb_consumer SERVER_BINARY VOCABULARY
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <iostream>
#include <opencv2/core.hpp>
#include <sstream>
#include <string>
#include <vector>

#include "hbrb/dbow2_compat.h"

#if __cplusplus > 201402L
#error "this consumer checks the public headers at C++11 and C++14"
#endif

namespace {

// The whole of a file; empty when it cannot be read.
std::string ReadFile(const std::string& path) {
  std::ifstream in(path.c_str());
  std::ostringstream text;
  text << in.rdbuf();
  return text.str();
}

// The port the server names in its start-up line ("... (port N)") in its log
// `log_path`; 0 when `server` exits first or 120 s pass without it.
int WaitForPort(pid_t server, const std::string& log_path) {
  for (int tick = 0; tick < 1200; ++tick) {
    const std::string log = ReadFile(log_path);
    const std::string::size_type at = log.find("(port ");
    if (at != std::string::npos) {
      const int port = std::atoi(log.c_str() + at + 6);
      if (port > 0) return port;
    }
    int status = 0;
    if (::waitpid(server, &status, WNOHANG) == server) return 0;
    ::usleep(100000);
  }
  return 0;
}

// Descriptors as ORB-SLAM hands them to DBoW2: one 1 x 32 CV_8U row each.
std::vector<cv::Mat> Descriptors(int n, unsigned seed) {
  cv::Mat all(n, 32, CV_8U);
  cv::RNG rng(seed);
  rng.fill(all, cv::RNG::UNIFORM, 0, 256);
  std::vector<cv::Mat> rows;
  for (int i = 0; i < n; ++i) rows.push_back(all.row(i));
  return rows;
}

int failures = 0;
void Expect(bool ok, const std::string& what) {
  if (!ok) {
    std::cerr << "FAILED: " << what << "\n";
    ++failures;
  }
}

}  // namespace

int main(int argc, char** argv) {
  if (argc != 3) {
    std::cerr << "usage: hbrb_consumer SERVER_BINARY VOCABULARY\n";
    return 2;
  }
  const std::string server_binary = argv[1];
  const std::string vocabulary_path = argv[2];
  // The server takes the kernel's port and names it in its start-up line; its
  // log goes to a file, which nothing has to keep draining.
  char log_path[] = "/tmp/hbrb_consumer_server_XXXXXX";
  const int log_fd = ::mkstemp(log_path);
  if (log_fd < 0) {
    std::perror("mkstemp");
    return 1;
  }
  const pid_t server = ::fork();
  if (server == 0) {
    ::dup2(log_fd, 1);
    ::dup2(log_fd, 2);
    ::execl(server_binary.c_str(), server_binary.c_str(), "--vocab", vocabulary_path.c_str(),
            "--listen", "127.0.0.1:0", static_cast<char*>(0));
    std::perror("exec");
    ::_exit(127);
  }
  ::close(log_fd);
  const int port = WaitForPort(server, log_path);
  if (port == 0) {
    std::cerr << "FAILED: the server named no port; its log:\n" << ReadFile(log_path);
    ::kill(server, SIGKILL);
    ::waitpid(server, 0, 0);
    ::unlink(log_path);
    return 1;
  }
  std::ostringstream listen;
  listen << "127.0.0.1:" << port;

  int status = 0;
  try {
    hbrb::client::ClientOptions options;
    options.server = listen.str();
    // The server may still be loading its vocabulary: the first call waits.
    options.wait_for_ready = true;
    options.deadline = std::chrono::milliseconds(120000);
    hbrb::client::Connection connection = hbrb::client::Connection::Open(options);

    hbrb::dbow2::Vocabulary local;
    Expect(local.loadFromTextFile(vocabulary_path), "loadFromTextFile: " + local.last_error());
    const hbrb::dbow2::Vocabulary remote = hbrb::dbow2::Vocabulary::Remote(connection);
    Expect(local.size() == remote.size() && local.size() > 0, "size()");
    Expect(local.checksum() == remote.checksum(), "the server serves the same tree");
    Expect(local.getScoringType() == remote.getScoringType(), "scoring type");

    hbrb::client::KeyFrameDatabaseClient database(connection, "consumer");
    std::vector<hbrb::dbow2::BowVector> bows;
    for (unsigned id = 0; id < 6; ++id) {
      const std::vector<cv::Mat> features = Descriptors(300, 100 + id);
      hbrb::dbow2::BowVector local_bow, remote_bow;
      hbrb::dbow2::FeatureVector local_features, remote_features;
      local.transform(features, local_bow, local_features, 1);
      remote.transform(features, remote_bow, remote_features, 1);
      Expect(!local_bow.empty(), "a bag of words");
      Expect(local_bow == remote_bow, "local and remote BowVector");
      Expect(local_features == remote_features, "local and remote FeatureVector");
      database.add(id, remote_bow);
      bows.push_back(remote_bow);
    }
    Expect(database.size() == 6, "six keyframes held");
    Expect(local.score(bows[2], bows[2]) > local.score(bows[2], bows[3]), "score()");
    // Relocalising on keyframe 2's own bag finds keyframe 2 (no covisibility).
    const std::vector<hbrb::client::KeyFrameId> candidates =
        database.DetectRelocalizationCandidates(bows[2], hbrb::client::BestCovisibles());
    Expect(std::find(candidates.begin(), candidates.end(), 2u) != candidates.end(),
           "relocalisation candidate 2");
    std::cout << "hbrb consumer (C++" << (__cplusplus >= 201402L ? 14 : 11) << "): " << local.size()
              << " words, " << candidates.size() << " relocalisation candidates\n";
  } catch (const std::exception& e) {
    std::cerr << "FAILED: " << e.what() << "\n";
    ++failures;
  }
  ::kill(server, SIGTERM);
  ::waitpid(server, &status, 0);
  if (failures != 0) std::cerr << "the server's log:\n" << ReadFile(log_path);
  ::unlink(log_path);
  return failures == 0 ? 0 : 1;
}
