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
  v1::KeyFrameDatabaseService::Stub& keyframes() { return *keyframes_; }
  VocabularyIdentity pinned() const;
  VocabularyIdentity Repin();
  void CheckPinned(std::uint32_t checksum, const std::string& method) const;

 private:
  Client client_;
  std::unique_ptr<v1::KeyFrameDatabaseService::Stub> keyframes_;
  mutable std::mutex mutex_;
  VocabularyIdentity pinned_;
};

// DBoW2's maps from and to the library's sorted vectors.
BowVector BowFromMap(const dbow2::BowVector& map);
void BowToMap(const BowVector& bow, dbow2::BowVector* map);
void FeaturesToMap(const FeatureVector& features, dbow2::FeatureVector* map);

}  // namespace hbrb::client
