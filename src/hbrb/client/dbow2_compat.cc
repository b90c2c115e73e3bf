#include "hbrb/client/dbow2_compat.h"

#include <utility>

#include "hbrb/client/connection_impl.h"
#include "hbrb/core/scoring.h"
#include "hbrb/core/vocabulary.h"
#include "hbrb/io/io.h"

namespace hbrb::dbow2 {

// Exactly one of `local` and `connection` is set.
class Vocabulary::Impl {
 public:
  VocabularyPtr local;
  std::optional<client::Connection> connection;
};

namespace {

template <typename Enum>
Enum DBoW2Enum(auto value) {
  return static_cast<Enum>(static_cast<int>(value));
}

}  // namespace

Vocabulary::Vocabulary() = default;
Vocabulary::Vocabulary(std::shared_ptr<const Impl> impl) : impl_(std::move(impl)) {}

Vocabulary Vocabulary::Remote(const client::Connection& connection) {
  auto impl = std::make_shared<Impl>();
  impl->connection = connection;
  return Vocabulary(std::move(impl));
}

Vocabulary Vocabulary::FromFile(const std::string& path) {
  auto impl = std::make_shared<Impl>();
  impl->local = LoadVocabulary(path).vocabulary;
  return Vocabulary(std::move(impl));
}

bool Vocabulary::loadFromTextFile(const std::string& path) {
  try {
    *this = FromFile(path);
    last_error_.clear();
    return true;
  } catch (const std::exception& e) {
    last_error_ = e.what();
    return false;
  }
}

const Vocabulary::Impl& Vocabulary::checked() const {
  if (impl_ == nullptr) {
    throw Error(ErrorCode::kFailedPrecondition,
                "the vocabulary is empty: load a file or connect to a server first");
  }
  return *impl_;
}

bool Vocabulary::empty() const { return impl_ == nullptr; }
bool Vocabulary::remote() const { return impl_ != nullptr && impl_->connection.has_value(); }

unsigned int Vocabulary::size() const {
  const Impl& impl = checked();
  if (impl.local) return static_cast<unsigned int>(impl.local->num_words());
  return static_cast<unsigned int>(impl.connection->pinned().words);
}

int Vocabulary::getBranchingFactor() const {
  const Impl& impl = checked();
  return impl.local ? impl.local->k() : impl.connection->pinned().branching;
}

int Vocabulary::getDepthLevels() const {
  const Impl& impl = checked();
  return impl.local ? impl.local->L() : impl.connection->pinned().depth;
}

ScoringType Vocabulary::getScoringType() const {
  const Impl& impl = checked();
  return impl.local ? DBoW2Enum<ScoringType>(impl.local->scoring())
                    : impl.connection->pinned().scoring;
}

WeightingType Vocabulary::getWeightingType() const {
  const Impl& impl = checked();
  return impl.local ? DBoW2Enum<WeightingType>(impl.local->weighting())
                    : impl.connection->pinned().weighting;
}

std::uint32_t Vocabulary::checksum() const {
  const Impl& impl = checked();
  return impl.local ? impl.local->checksum() : impl.connection->pinned().checksum;
}

namespace {

void TransformWith(const Vocabulary::Impl& impl, const unsigned char* descriptors, std::size_t n,
                   BowVector& v, FeatureVector* fv, int levelsup) {
  hbrb::BowVector bow;
  hbrb::FeatureVector features;
  if (impl.local) {
    impl.local->Transform(descriptors, n, &bow, fv != nullptr ? &features : nullptr, levelsup);
  } else {
    client::Connection::Impl& connection = impl.connection->impl();
    TransformResult result =
        connection.client().Transform(descriptors, n, fv != nullptr, fv != nullptr ? levelsup : 0);
    connection.CheckPinned(result.vocabulary_checksum, "Transform");
    bow = std::move(result.bow);
    features = std::move(result.features);
  }
  client::BowToMap(bow, &v);
  if (fv != nullptr) client::FeaturesToMap(features, fv);
}

}  // namespace

void Vocabulary::transform(const unsigned char* descriptors, std::size_t n,
                           std::map<WordId, WordValue>& v) const {
  TransformWith(checked(), descriptors, n, v, nullptr, 0);
}

void Vocabulary::transform(const unsigned char* descriptors, std::size_t n,
                           std::map<WordId, WordValue>& v,
                           std::map<NodeId, std::vector<unsigned int>>& fv, int levelsup) const {
  if (levelsup < 0) {
    throw Error(ErrorCode::kInvalidArgument,
                "levelsup: " + std::to_string(levelsup) + " (must be at least 0)");
  }
  TransformWith(checked(), descriptors, n, v, &fv, levelsup);
}

double Vocabulary::score(const std::map<WordId, WordValue>& a,
                         const std::map<WordId, WordValue>& b) const {
  const hbrb::ScoringType scoring = static_cast<hbrb::ScoringType>(getScoringType());
  return hbrb::Score(client::BowFromMap(a), client::BowFromMap(b), scoring);
}

}  // namespace hbrb::dbow2
