// A C++11 program built against the installed hbrb package. It starts the
// installed hbrb_server on a loopback port, then uses what a DBoW2-based SLAM
// system uses: DBoW2-typed transforms (local file and remote server, which
// must agree), score(), size(), and the keyframe database.
//
// Usage: hbrb_consumer SERVER_BINARY VOCABULARY
#include <netinet/in.h>
#include <signal.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cstdio>
#include <cstdlib>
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

int FreeLoopbackPort() {
  const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in address = sockaddr_in();
  address.sin_family = AF_INET;
  address.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  address.sin_port = 0;
  socklen_t length = sizeof(address);
  if (fd < 0 || ::bind(fd, reinterpret_cast<sockaddr*>(&address), sizeof(address)) != 0 ||
      ::getsockname(fd, reinterpret_cast<sockaddr*>(&address), &length) != 0) {
    std::perror("socket");
    std::exit(1);
  }
  const int port = ntohs(address.sin_port);
  ::close(fd);
  return port;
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
  std::ostringstream listen;
  listen << "127.0.0.1:" << FreeLoopbackPort();
  const pid_t server = ::fork();
  if (server == 0) {
    ::execl(server_binary.c_str(), server_binary.c_str(), "--vocab", vocabulary_path.c_str(),
            "--listen", listen.str().c_str(), static_cast<char*>(0));
    std::perror("exec");
    ::_exit(127);
  }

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
  return failures == 0 ? 0 : 1;
}
