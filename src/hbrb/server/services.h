// The gRPC service classes (callback API), one per service of
// proto/hbrb/v1/hbrb.proto, each in <service>_service.cc with its reactors;
// what they share is in call_helpers.h. Thin: each call validates, authorises
// and hands over to the library.
#pragma once

#include <grpcpp/impl/service_type.h>

#include <memory>

#include "hbrb/server/server.h"

namespace hbrb::server {

std::unique_ptr<grpc::Service> MakeVocabularyService(const ServiceContext& context);
std::unique_ptr<grpc::Service> MakePlaceDatabaseService(const ServiceContext& context);
std::unique_ptr<grpc::Service> MakeTrainingService(const ServiceContext& context);
std::unique_ptr<grpc::Service> MakeKeyFrameDatabaseService(const ServiceContext& context);

}  // namespace hbrb::server
