// The library side of Connection (not installed): the C++20 client, the
// keyframe stub and the pin, plus the conversions between DBoW2's maps and
// the library's vectors.
#pragma once

#include <memory>
#include <mutex>
#include <string>

#include "hbrb/client/client.h"
#include "hbrb/client/connection.h"
#include "hbrb/core/types.h"
#include "hbrb/v1/keyframes.grpc.pb.h"

namespace hbrb::client {

class Connection::Impl {
 public:
  explicit Impl(const ClientOptions& options);

  Client& client() { return client_; }
  // The keyframe stub for a call that may (`idempotent`) or may not be
  // repeated, on the database route.
  v1::KeyFrameDatabaseService::Stub& keyframes(bool idempotent) {
    return idempotent ? *keyframes_ : *keyframes_once_;
  }
  // Runs one keyframe-database call of `database` (see Client::Call).
  template <typename Call>
  void KeyFrameCall(const char* method, const std::string& database, bool idempotent, Call&& call) {
    v1::KeyFrameDatabaseService::Stub& stub = keyframes(idempotent);
    client_.Call(
        method, [&](grpc::ClientContext& context) { return call(stub, context); }, database);
  }
  VocabularyIdentity pinned() const;
  VocabularyIdentity Repin();
  void CheckPinned(std::uint32_t checksum, const std::string& method) const;

 private:
  Client client_;
  std::unique_ptr<v1::KeyFrameDatabaseService::Stub> keyframes_;       // Retried.
  std::unique_ptr<v1::KeyFrameDatabaseService::Stub> keyframes_once_;  // Never retried.
  mutable std::mutex mutex_;
  VocabularyIdentity pinned_;
};

// DBoW2's maps from and to the library's sorted vectors.
BowVector BowFromMap(const dbow2::BowVector& map);
void BowToMap(const BowVector& bow, dbow2::BowVector* map);
void FeaturesToMap(const FeatureVector& features, dbow2::FeatureVector* map);

}  // namespace hbrb::client
