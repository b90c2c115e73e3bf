#include "hbrb/client/connection.h"

#include <grpcpp/grpcpp.h>

#include <cstdio>
#include <utility>

#include "hbrb/client/connection_impl.h"

namespace hbrb::client {
namespace {

std::string PinMessage(std::uint32_t pinned, std::uint32_t answered, const std::string& method) {
  char text[512];
  std::snprintf(text, sizeof(text),
                "%s: the server serves vocabulary %08x, but this client expects %08x (its "
                "pin or expected_vocabulary: the served one was swapped, or the replicas "
                "disagree; word ids of two vocabularies do not mix: Repin() adopts the served "
                "one on purpose)",
                method.c_str(), answered, pinned);
  return text;
}

}  // namespace

VocabularyChangedError::VocabularyChangedError(std::uint32_t pinned, std::uint32_t answered,
                                               const std::string& method)
    : Error(ErrorCode::kFailedPrecondition, PinMessage(pinned, answered, method)),
      pinned_(pinned),
      answered_(answered) {}

Connection::Impl::Impl(const ClientOptions& options)
    : client_(options),
      keyframes_(v1::KeyFrameDatabaseService::NewStub(
          client_.channel(Client::Route::kDatabases, /*retried=*/true))),
      keyframes_once_(v1::KeyFrameDatabaseService::NewStub(
          client_.channel(Client::Route::kDatabases, /*retried=*/false))) {}

VocabularyIdentity Connection::Impl::pinned() const {
  std::lock_guard lock(mutex_);
  return pinned_;
}

VocabularyIdentity Connection::Impl::Repin() {
  const VocabularyInfo info = client_.Info();
  VocabularyIdentity identity;
  identity.checksum = info.checksum;
  identity.branching = info.k;
  identity.depth = info.L;
  identity.words = info.num_words;
  identity.scoring = static_cast<dbow2::ScoringType>(static_cast<int>(info.scoring));
  identity.weighting = static_cast<dbow2::WeightingType>(static_cast<int>(info.weighting));
  std::lock_guard lock(mutex_);
  pinned_ = identity;
  // Every later call carries the pin, so a server serving another vocabulary
  // refuses it before doing any work.
  client_.ExpectVocabulary(identity.checksum);
  return identity;
}

void Connection::Impl::CheckPinned(std::uint32_t checksum, const std::string& method) const {
  const std::uint32_t pinned = this->pinned().checksum;
  if (checksum != pinned) throw VocabularyChangedError(pinned, checksum, method);
}

Connection::Connection(std::shared_ptr<Impl> impl) : impl_(std::move(impl)) {}

Connection Connection::Open(const ClientOptions& options) {
  options.Check();
  auto impl = std::make_shared<Impl>(options);
  const std::optional<std::uint32_t> expected = impl->client().expected_vocabulary();
  const VocabularyInfo served = impl->client().Info();
  if (expected && served.checksum != *expected) {
    char message[200];
    std::snprintf(message, sizeof(message),
                  "%s serves vocabulary %08x, not the expected %08x (expected_vocabulary)",
                  options.server.c_str(), served.checksum, *expected);
    throw Error(ErrorCode::kFailedPrecondition, message);
  }
  impl->Repin();
  return Connection(std::move(impl));
}

VocabularyIdentity Connection::pinned() const { return impl_->pinned(); }
VocabularyIdentity Connection::Repin() { return impl_->Repin(); }
void Connection::CheckPinned(std::uint32_t checksum, const std::string& method) const {
  impl_->CheckPinned(checksum, method);
}

BowVector BowFromMap(const dbow2::BowVector& map) {
  BowVector bow;
  bow.reserve(map.size());
  for (const auto& [word, value] : map) bow.push_back(BowEntry{word, value});
  return bow;
}

void BowToMap(const BowVector& bow, dbow2::BowVector* map) {
  map->clear();
  for (const BowEntry& entry : bow) map->emplace_hint(map->end(), entry.word, entry.value);
}

void FeaturesToMap(const FeatureVector& features, dbow2::FeatureVector* map) {
  map->clear();
  for (const FeatureNode& node : features) {
    map->emplace_hint(map->end(), node.node,
                      std::vector<unsigned int>(node.features.begin(), node.features.end()));
  }
}

}  // namespace hbrb::client
