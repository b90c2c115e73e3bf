// An in-process hbrb server on a loopback port for the client tests, with a
// trainer that makes a random tree (so ActivateVocabulary can swap it).
#pragma once

#include <memory>
#include <string>

#include "hbrb/client/client.h"
#include "hbrb/client/connection.h"
#include "hbrb/server/server.h"
#include "test_support.h"

namespace hbrb::testing {

inline VocabularyPtr RandomTestVocabulary(std::uint32_t seed, int k = 8, int L = 3) {
  return Vocabulary::FromSpec(RandomTreeSpec(k, L, seed), "random tree");
}

class ClientTestServer {
 public:
  explicit ClientTestServer(VocabularyPtr vocabulary) {
    server::ServerOptions options;
    options.listen = "127.0.0.1:0";
    server::TrainerFunction trainer = [](TrainingSet, const TrainingJobOptions& job,
                                         const server::JobProgress&, const server::JobCancelled&) {
      return RandomTestVocabulary(static_cast<std::uint32_t>(job.seed) + 1000, job.k, job.L);
    };
    server_ = std::make_unique<server::Server>(
        server::MakeServedVocabulary(std::move(vocabulary), VocabularyFormat::kNative, "test"),
        options, std::move(trainer));
    server_->Start();
  }
  client::ClientOptions Options() const {
    client::ClientOptions options;
    options.server = "127.0.0.1:" + std::to_string(server_->port());
    options.deadline = std::chrono::milliseconds(20000);
    return options;
  }
  // Trains (randomly) and activates a new vocabulary of the same shape.
  std::uint32_t SwapVocabulary(std::uint64_t seed, int k = 8, int L = 3) {
    client::Client client(Options());
    TrainingJobOptions job;
    job.k = k;
    job.L = L;
    job.seed = seed;
    const std::string id = client.UploadTraining(job, {RandomDescriptors(64, 5)});
    client.WatchJob(id);
    return client.ActivateVocabulary(id).checksum;
  }
  server::Server& operator*() { return *server_; }

 private:
  std::unique_ptr<server::Server> server_;
};

}  // namespace hbrb::testing
