// The access log: one info-level line per finished call (method, peer,
// status name, latency, request and response bytes), written by a gRPC
// server interceptor, which sees every call, the health and reflection
// services' included.
#pragma once

#include <grpcpp/support/server_interceptor.h>

#include <memory>

namespace hbrb::server {

// The interceptor factory to give ServerBuilder (without it nothing is
// logged and nothing is measured).
std::unique_ptr<grpc::experimental::ServerInterceptorFactoryInterface> MakeAccessLogFactory();

}  // namespace hbrb::server
