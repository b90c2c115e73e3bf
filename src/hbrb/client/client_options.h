// How a client reaches hbrb_server. C++11, for the public headers.
#pragma once

#include <chrono>
#include <cstddef>
#include <string>
#include <vector>

namespace hbrb {
namespace client {

// Where calls go. Each address is one of: host:port (every address the name
// resolves to), a comma-separated list of IP literals ("127.0.0.1:50051,
// 127.0.0.1:50052", "[::1]:1,[::1]:2"), or a gRPC target ("dns:///name:port",
// "ipv4:a:p,b:p", "unix:/path"). Calls are balanced round-robin over the
// addresses, which suits stateless vocabulary replicas or several proxies.
// Databases and training jobs live on one server each: without a proxy that
// routes them (deploy/nginx), point database_server and training_server at
// the server that holds them.
struct ClientOptions {
  std::string server = "127.0.0.1:50051";  // Vocabulary calls, and every call by default.
  std::string database_server;  // Place and keyframe database calls; empty = server. Each such
                                // call carries the database name as x-hbrb-database metadata,
                                // by which a proxy routes it to its shard.
  std::string training_server;  // Training calls; empty = server.
  // Every shard's own address (directly, or by a proxy route to that shard):
  // when given, ListDatabases asks each one and merges the answers.
  std::vector<std::string> shards;
  // The vocabulary every call expects (Info's checksum, 8 hex digits), sent
  // as x-hbrb-vocabulary: a server serving another answers
  // FAILED_PRECONDITION. Empty = none; a Connection sends the one it pins.
  std::string expected_vocabulary;
  std::chrono::milliseconds deadline{30000};  // Per-call deadline (streams: whole stream).
  // Tries of an idempotent call that fails UNAVAILABLE (1 to 5; gRPC's retry
  // policy in the channel's service config, so the retries stay within the
  // deadline). Calls that change state are never retried.
  int max_attempts = 3;
  // Calls wait (up to their deadline) for a server that cannot be reached
  // yet instead of failing UNAVAILABLE at once: for a client started
  // together with its server.
  bool wait_for_ready = false;
  std::chrono::milliseconds retry_backoff{200};  // Upper bound of the first retry delay
                                                 // (jittered), doubled each time up to 5 s
                                                 // (or itself if longer). 0 to 60 s.
  // A server that cannot be reached is tried again after retry_backoff (or
  // this, if shorter), then after waits 1.6 times longer each (jittered by
  // 20%) up to this: a client whose server restarts is connected again
  // within about this long of the server being back (gRPC's own default
  // waits up to 120 s). 1 ms to 120 s.
  std::chrono::milliseconds max_reconnect_backoff{1000};
  std::string token;                          // Bearer token; empty = none sent.
  bool tls = false;                           // Connect over TLS.
  std::string tls_ca;                         // PEM CA file for the server; empty = system roots.
  std::string tls_cert;                       // PEM client certificate (mTLS).
  std::string tls_key;                        // PEM key of tls_cert.
  std::string tls_server_name;                // Name to verify instead of the host.
  std::size_t max_message_bytes = 64u << 20;  // Largest message sent or received.

  // Throws Error (kInvalidArgument) naming the field: an empty server, an
  // address list that is not IP literals of one family, an
  // expected_vocabulary that is not 8 hex digits, a deadline below 1 ms,
  // max_attempts outside 1 to 5, a retry_backoff outside 0 to 60 s, a
  // max_reconnect_backoff outside 1 ms to 120 s, TLS files without tls,
  // max_message_bytes outside 4 KiB to 2 GiB - 1.
  void Check() const;
};

}  // namespace client
}  // namespace hbrb
