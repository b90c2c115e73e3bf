// hbrb.v1.PlaceDatabaseService: named place databases and loop detection.
#include <grpcpp/grpcpp.h>
#include <spdlog/spdlog.h>

#include <cstdio>
#include <memory>
#include <string>

#include "hbrb/loops/loop_detector.h"
#include "hbrb/place/place_store.h"
#include "hbrb/rpc/convert.h"
#include "hbrb/server/call_helpers.h"
#include "hbrb/server/services.h"
#include "hbrb/util/error.h"
#include "hbrb/v1/hbrb.grpc.pb.h"

namespace hbrb::server {
namespace {

DatabaseInfo DescribeDatabase(const std::string& name, const PlaceStore& database,
                              std::uint32_t served_checksum) {
  return DatabaseInfo{name, database.size(), database.vocabulary_checksum(), database.next_id(),
                      database.vocabulary_checksum() == served_checksum};
}

// A database and the served vocabulary, checked to belong together.
struct UsableDatabase {
  std::shared_ptr<PlaceStore> database;
  ServedVocabularyPtr served;
};

UsableDatabase OpenUsable(const ServiceContext& env, const std::string& name) {
  const ServedVocabularyPtr served_vocabulary = env.vocabulary->Get();
  const Vocabulary& vocabulary = *served_vocabulary->vocabulary;
  UsableDatabase result{
      env.databases->Get(name, VocabularyWords{vocabulary.checksum(),
                                               static_cast<std::uint32_t>(vocabulary.num_words())}),
      served_vocabulary};
  const std::uint32_t served = result.served->vocabulary->checksum();
  if (result.database->vocabulary_checksum() != served) {
    char message[256];
    std::snprintf(message, sizeof(message),
                  "database '%s' belongs to vocabulary %08x but %08x is served; serve that "
                  "vocabulary again or drop and recreate the database",
                  name.c_str(), result.database->vocabulary_checksum(), served);
    throw Error(ErrorCode::kFailedPrecondition, message);
  }
  return result;
}

// The vector of an AddEntry or Query request: its bow, or its descriptors
// transformed with the served vocabulary.
template <typename Request>
BowVector RequestVector(const Request& request, const Vocabulary& vocabulary) {
  if (request.has_bow()) {
    BowVector bow = proto::FromProto(request.bow(), "bow");
    CheckWords(bow, vocabulary, "bow");
    return bow;
  }
  const std::size_t n = proto::DescriptorCount(request.descriptors(), "descriptors");
  BowVector bow;
  vocabulary.Transform(proto::DescriptorData(request.descriptors()), n, &bow);
  return bow;
}

class PlaceDatabaseServiceImpl final : public v1::PlaceDatabaseService::CallbackService {
 public:
  explicit PlaceDatabaseServiceImpl(const ServiceContext& env) : env_(env) {}

  grpc::ServerUnaryReactor* CreateDatabase(grpc::CallbackServerContext* context,
                                           const v1::CreateDatabaseRequest* request,
                                           v1::DatabaseInfo* response) override {
    return Unary(env_, context, "CreateDatabase", Role::kWrite, [&] {
      CheckRoutedDatabase(*context, request->name());
      const ServedVocabularyPtr served = env_.vocabulary->Get();
      auto database = env_.databases->Create(request->name(), served->vocabulary->checksum(),
                                             served->vocabulary->scoring());
      proto::ToProto(DescribeDatabase(request->name(), *database, served->vocabulary->checksum()),
                     response);
      spdlog::info("database '{}' created", request->name());
      return grpc::Status::OK;
    });
  }

  grpc::ServerUnaryReactor* DropDatabase(grpc::CallbackServerContext* context,
                                         const v1::DropDatabaseRequest* request,
                                         v1::DropDatabaseResponse*) override {
    return Unary(env_, context, "DropDatabase", Role::kAdmin, [&] {
      CheckRoutedDatabase(*context, request->name());
      env_.databases->Drop(request->name());
      spdlog::info("database '{}' dropped", request->name());
      return grpc::Status::OK;
    });
  }

  grpc::ServerUnaryReactor* ListDatabases(grpc::CallbackServerContext* context,
                                          const v1::ListDatabasesRequest*,
                                          v1::ListDatabasesResponse* response) override {
    return Unary(env_, context, "ListDatabases", Role::kRead, [&] {
      const std::uint32_t served = env_.vocabulary->Get()->vocabulary->checksum();
      for (const auto& [name, database] : env_.databases->List()) {
        proto::ToProto(DescribeDatabase(name, *database, served), response->add_databases());
      }
      for (const auto& [name, error] : env_.databases->Unavailable()) {
        proto::ToProto(UnavailableDatabase{name, error}, response->add_unavailable());
      }
      return grpc::Status::OK;
    });
  }

  grpc::ServerUnaryReactor* GetDatabase(grpc::CallbackServerContext* context,
                                        const v1::GetDatabaseRequest* request,
                                        v1::DatabaseInfo* response) override {
    return Unary(env_, context, "GetDatabase", Role::kRead, [&] {
      CheckRoutedDatabase(*context, request->name());
      const std::uint32_t served = env_.vocabulary->Get()->vocabulary->checksum();
      proto::ToProto(
          DescribeDatabase(request->name(), *env_.databases->Get(request->name()), served),
          response);
      return grpc::Status::OK;
    });
  }

  grpc::ServerUnaryReactor* AddEntry(grpc::CallbackServerContext* context,
                                     const v1::AddEntryRequest* request,
                                     v1::AddEntryResponse* response) override {
    return DeferredUnary(env_, context, "AddEntry", Role::kWrite, [&](Finisher finish) {
      CheckRoutedDatabase(*context, request->database());
      UsableDatabase target = OpenUsable(env_, request->database());
      BowVector bow = RequestVector(*request, *target.served->vocabulary);
      EntryMetadata metadata{request->timestamp(), request->metadata()};
      // The callback must not own the database: it may run on the log's thread.
      target.database->AddDeferred(std::move(bow), std::move(metadata), {},
                                   [response, finish](EntryId id, std::exception_ptr failure) {
                                     if (!failure) response->set_entry_id(id);
                                     finish(CommitStatus(failure));
                                   });
    });
  }

  grpc::ServerUnaryReactor* EraseEntry(grpc::CallbackServerContext* context,
                                       const v1::EraseEntryRequest* request,
                                       v1::EraseEntryResponse*) override {
    return DeferredUnary(env_, context, "EraseEntry", Role::kWrite, [&](Finisher finish) {
      CheckRoutedDatabase(*context, request->database());
      env_.databases->Get(request->database())
          ->EraseDeferred(request->entry_id(), [finish](EntryId, std::exception_ptr failure) {
            finish(CommitStatus(failure));
          });
    });
  }

  grpc::ServerUnaryReactor* Query(grpc::CallbackServerContext* context,
                                  const v1::QueryRequest* request,
                                  v1::QueryResponse* response) override {
    return Unary(env_, context, "Query", Role::kRead, [&] {
      CheckRoutedDatabase(*context, request->database());
      UsableDatabase target = OpenUsable(env_, request->database());
      const BowVector bow = RequestVector(*request, *target.served->vocabulary);
      const DatabaseQueryOptions options = proto::QueryOptionsFromProto(*request);
      for (const DatabaseQueryResult& hit : target.database->Query(bow, options)) {
        proto::ToProto(hit, request->with_metadata(), response->add_results());
      }
      return grpc::Status::OK;
    });
  }

  grpc::ServerUnaryReactor* DetectLoop(grpc::CallbackServerContext* context,
                                       const v1::DetectLoopRequest* request,
                                       v1::DetectLoopResponse* response) override {
    const Role role = request->query_only() ? Role::kRead : Role::kWrite;
    return DeferredUnary(env_, context, "DetectLoop", role, [&, context](Finisher finish) {
      CheckRoutedDatabase(*context, request->database());
      // Options and frame are checked before any database or detector lock.
      const LoopDetectorOptions options = proto::FromProto(request->options());
      options.Check();
      const Frame frame = proto::FromProto(request->frame(), "frame");
      UsableDatabase target = OpenUsable(env_, request->database());
      if (target.served->vocabulary->scoring() == ScoringType::kKL) {
        throw Error(ErrorCode::kFailedPrecondition,
                    "the served vocabulary scores by KL, a divergence; loop detection needs a "
                    "similarity scoring");
      }
      // A read-only call runs against the writer's sequence without advancing
      // or replacing it.
      const std::shared_ptr<LoopDetector> detector =
          env_.databases->Detector(request->database(), target.database, target.served->vocabulary,
                                   options, request->query_only());
      // An added frame is answered once durable, without holding this thread.
      // A call whose deadline passes or that is cancelled stops its geometric
      // check (and releases the detector) within a bounded time.
      detector->DetectDeferred(
          frame, !request->query_only(),
          [response, finish](const LoopResult& result, std::exception_ptr failure) {
            if (!failure) proto::ToProto(result, response);
            finish(CommitStatus(failure));
          },
          [context] { return DeadlinePassed(context); });
    });
  }

 private:
  const ServiceContext& env_;
};

}  // namespace

std::unique_ptr<grpc::Service> MakePlaceDatabaseService(const ServiceContext& context) {
  return std::make_unique<PlaceDatabaseServiceImpl>(context);
}

}  // namespace hbrb::server
