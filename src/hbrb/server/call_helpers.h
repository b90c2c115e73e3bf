// What the service classes share: the shape of a handler (authorise, run,
// count, finish), exceptions turned into statuses, and the descriptions of
// served things that more than one service answers with.
#pragma once

#include <grpcpp/grpcpp.h>

#include <chrono>
#include <exception>
#include <functional>
#include <string>

#include "hbrb/core/types.h"
#include "hbrb/core/vocabulary.h"
#include "hbrb/rpc/service_types.h"
#include "hbrb/server/auth.h"
#include "hbrb/server/served_vocabulary.h"
#include "hbrb/server/server.h"

namespace hbrb::server {

// Runs a handler body, turning every exception into a status: no library
// exception escapes a handler.
grpc::Status Guarded(const std::function<grpc::Status()>& body);

// Counts one finished call (ServerStats::Record: counters, latency histogram,
// the access line).
class CallRecord {
 public:
  CallRecord(ServerStats* stats, const char* method, const grpc::ServerContextBase* context);
  void Done(const grpc::Status& status);

 private:
  ServerStats* stats_;
  const char* method_;
  const grpc::ServerContextBase* context_;
  std::chrono::steady_clock::time_point start_;
};

// OK unless the call carries proto::kExpectedVocabularyKey (hbrb/rpc/metadata.h)
// and `served` is another
// vocabulary (FAILED_PRECONDITION, naming both) or the value is not 8 hex
// digits (INVALID_ARGUMENT).
grpc::Status CheckExpectedVocabulary(const grpc::ServerContextBase& context,
                                     const Vocabulary& served);

// A database call's x-hbrb-database metadata (proto::kDatabaseKey, by which
// a fleet's proxy routed it to this shard), when present, must name the
// database the request names: a call routed by one name and acting on
// another would create or look for that database on a shard not its own.
// Throws Error (kInvalidArgument) naming both.
void CheckRoutedDatabase(const grpc::ServerContextBase& context, const std::string& database);

// The common shape of every unary handler: authorise, check the expected
// vocabulary, run, count.
grpc::ServerUnaryReactor* Unary(const ServiceContext& env, grpc::CallbackServerContext* context,
                                const char* method, Role role,
                                const std::function<grpc::Status()>& body);

// A unary handler whose answer may come later: `body` gets the function that
// finishes the call and must call it exactly once, now or from another
// thread, unless it throws (the call then finishes with the error). Writes
// answer once their record is durable without holding a gRPC thread.
using Finisher = std::function<void(const grpc::Status&)>;
grpc::ServerUnaryReactor* DeferredUnary(const ServiceContext& env,
                                        grpc::CallbackServerContext* context, const char* method,
                                        Role role, const std::function<void(Finisher)>& body);

// The status of a deferred commit.
grpc::Status CommitStatus(std::exception_ptr failure);

bool DeadlinePassed(const grpc::CallbackServerContext* context);

// What Info (and ActivateVocabulary) tell about the served vocabulary.
VocabularyInfo DescribeServed(const ServedVocabulary& served);

// Word ids of a client vector must exist in the vocabulary; throws Error
// (kInvalidArgument) naming `field`.
void CheckWords(const BowVector& bow, const Vocabulary& vocabulary, const std::string& field);

}  // namespace hbrb::server
