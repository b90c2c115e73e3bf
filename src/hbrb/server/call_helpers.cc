#include "hbrb/server/call_helpers.h"

#include <spdlog/spdlog.h>

#include <memory>
#include <new>
#include <string_view>

#include "hbrb/rpc/convert.h"
#include "hbrb/rpc/metadata.h"
#include "hbrb/util/error.h"

namespace hbrb::server {

using Clock = std::chrono::steady_clock;

grpc::Status Guarded(const std::function<grpc::Status()>& body) {
  try {
    return body();
  } catch (const Error& e) {
    return proto::ToStatus(e);
  } catch (const std::bad_alloc&) {
    return grpc::Status(grpc::StatusCode::RESOURCE_EXHAUSTED, "server out of memory");
  } catch (const std::exception& e) {
    return grpc::Status(
        grpc::StatusCode::INTERNAL,
        proto::Abbreviate(std::string("internal error: ") + e.what(), proto::kMaxStatusMessage));
  }
}

CallRecord::CallRecord(ServerStats* stats, const char* method,
                       const grpc::ServerContextBase* context)
    : stats_(stats), method_(method), context_(context), start_(Clock::now()) {}

void CallRecord::Done(const grpc::Status& status) {
  stats_->Record(method_, *context_, status, Clock::now() - start_);
}

grpc::Status CheckExpectedVocabulary(const grpc::ServerContextBase& context,
                                     const Vocabulary& served) {
  const auto& metadata = context.client_metadata();
  const auto found = metadata.find(proto::kExpectedVocabularyKey);
  if (found == metadata.end()) return grpc::Status::OK;
  const std::string_view text(found->second.data(), found->second.size());
  const std::optional<std::uint32_t> expected = proto::ParseChecksumHex(text);
  if (!expected) {
    return grpc::Status(grpc::StatusCode::INVALID_ARGUMENT,
                        std::string(proto::kExpectedVocabularyKey) + " metadata: \"" +
                            proto::Abbreviate(std::string(text), 64) +
                            "\" is not a checksum of 8 hexadecimal digits");
  }
  if (*expected == served.checksum()) return grpc::Status::OK;
  return grpc::Status(grpc::StatusCode::FAILED_PRECONDITION,
                      proto::VocabularyMismatchMessage(served.checksum(), *expected));
}

void CheckRoutedDatabase(const grpc::ServerContextBase& context, const std::string& database) {
  const auto& metadata = context.client_metadata();
  const auto found = metadata.find(proto::kDatabaseKey);
  if (found == metadata.end()) return;
  const std::string_view routed(found->second.data(), found->second.size());
  if (routed == database) return;
  throw Error(ErrorCode::kInvalidArgument,
              std::string(proto::kDatabaseKey) + " metadata \"" +
                  proto::Abbreviate(std::string(routed), 128) +
                  "\" names another database than the request's \"" +
                  proto::Abbreviate(database, 128) +
                  "\" (the proxy routes by the metadata: the two must agree)");
}

grpc::ServerUnaryReactor* Unary(const ServiceContext& env, grpc::CallbackServerContext* context,
                                const char* method, Role role,
                                const std::function<grpc::Status()>& body) {
  grpc::ServerUnaryReactor* reactor = context->DefaultReactor();
  CallRecord record(env.stats, method, context);
  grpc::Status status = env.authorizer->Check(*context, role);
  if (status.ok()) status = CheckExpectedVocabulary(*context, *env.vocabulary->Get()->vocabulary);
  if (status.ok()) status = Guarded(body);
  record.Done(status);
  reactor->Finish(status);
  return reactor;
}

grpc::ServerUnaryReactor* DeferredUnary(const ServiceContext& env,
                                        grpc::CallbackServerContext* context, const char* method,
                                        Role role, const std::function<void(Finisher)>& body) {
  grpc::ServerUnaryReactor* reactor = context->DefaultReactor();
  auto record = std::make_shared<CallRecord>(env.stats, method, context);
  auto finish = [reactor, record](const grpc::Status& status) {
    record->Done(status);
    reactor->Finish(status);
  };
  grpc::Status status = env.authorizer->Check(*context, role);
  if (status.ok()) status = CheckExpectedVocabulary(*context, *env.vocabulary->Get()->vocabulary);
  if (!status.ok()) {
    finish(status);
    return reactor;
  }
  bool started = false;
  status = Guarded([&] {
    body(finish);
    started = true;
    return grpc::Status::OK;
  });
  if (!started) finish(status);
  return reactor;
}

grpc::Status CommitStatus(std::exception_ptr failure) {
  if (!failure) return grpc::Status::OK;
  return Guarded([&]() -> grpc::Status { std::rethrow_exception(failure); });
}

bool DeadlinePassed(const grpc::CallbackServerContext* context) {
  return context->deadline() < std::chrono::system_clock::now() || context->IsCancelled();
}

VocabularyInfo DescribeServed(const ServedVocabulary& served) {
  const Vocabulary& vocabulary = *served.vocabulary;
  VocabularyInfo info;
  info.k = vocabulary.k();
  info.L = vocabulary.L();
  info.num_words = vocabulary.num_words();
  info.num_nodes = vocabulary.num_nodes();
  info.scoring = vocabulary.scoring();
  info.weighting = vocabulary.weighting();
  info.checksum = vocabulary.checksum();
  info.source_format = served.format;
  info.source = served.source;
  info.server_version = HBRB_VERSION;
  info.memory_bytes = vocabulary.memory_bytes();
  info.dead_words = served.stats.dead_words;
  info.nodes_at_depth.assign(served.stats.nodes_at_depth.begin(),
                             served.stats.nodes_at_depth.end());
  return info;
}

void CheckWords(const BowVector& bow, const Vocabulary& vocabulary, const std::string& field) {
  if (!bow.empty() && bow.back().word >= vocabulary.num_words()) {
    throw Error(ErrorCode::kInvalidArgument, field + ": word id " +
                                                 std::to_string(bow.back().word) +
                                                 " is not below the vocabulary's " +
                                                 std::to_string(vocabulary.num_words()) + " words");
  }
}

}  // namespace hbrb::server
