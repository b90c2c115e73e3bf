#include "hbrb/server/served_vocabulary.h"

namespace hbrb::server {

ServedVocabularyPtr MakeServedVocabulary(VocabularyPtr vocabulary, VocabularyFormat format,
                                         std::string source) {
  auto served = std::make_shared<ServedVocabulary>();
  served->stats = vocabulary->Stats();
  served->vocabulary = std::move(vocabulary);
  served->format = format;
  served->source = std::move(source);
  return served;
}

}  // namespace hbrb::server
