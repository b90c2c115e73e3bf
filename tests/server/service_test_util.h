// Helpers shared by the service tests.
#pragma once

#include <grpcpp/grpcpp.h>

#include "hbrb/client/client.h"

namespace hbrb {

// The status code a client call ends with (OK when it does not throw).
template <typename Call>
grpc::StatusCode CodeOf(Call&& call) {
  try {
    call();
  } catch (const client::RpcError& e) {
    return e.status_code();
  }
  return grpc::StatusCode::OK;
}

}  // namespace hbrb
