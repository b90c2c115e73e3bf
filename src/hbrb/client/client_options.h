// How a client reaches hbrb_server. C++11, for the public headers.
#pragma once

#include <chrono>
#include <cstddef>
#include <string>

namespace hbrb {
namespace client {

struct ClientOptions {
  std::string server = "127.0.0.1:50051";        // host:port of hbrb_server.
  std::chrono::milliseconds deadline{30000};     // Per-call deadline (streams: whole stream).
  int max_attempts = 3;                          // Tries of an idempotent call on UNAVAILABLE.
  std::chrono::milliseconds retry_backoff{200};  // First retry delay, doubled each time.
  std::string token;                             // Bearer token; empty = none sent.
  bool tls = false;                              // Connect over TLS.
  std::string tls_ca;                         // PEM CA file for the server; empty = system roots.
  std::string tls_cert;                       // PEM client certificate (mTLS).
  std::string tls_key;                        // PEM key of tls_cert.
  std::string tls_server_name;                // Name to verify instead of the host.
  std::size_t max_message_bytes = 64u << 20;  // Largest message sent or received.

  // Throws Error (kInvalidArgument) naming the field: an empty server, a
  // deadline below 1 ms, max_attempts below 1, a negative backoff, TLS files
  // without tls, max_message_bytes outside 4 KiB to 2 GiB - 1.
  void Check() const;
};

}  // namespace client
}  // namespace hbrb
