// Bearer-token authorisation with roles.
#pragma once

#include <grpcpp/server_context.h>
#include <grpcpp/support/status.h>
#include <grpcpp/support/string_ref.h>

#include <optional>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

namespace hbrb::server {

// What a token may do. kAdmin implies every other role.
enum class Role : unsigned {
  kRead = 1,   // Info, transforms, scores, database listing and queries.
  kWrite = 2,  // Database creation, additions and erasures.
  kTrain = 4,  // Training uploads, watching, cancelling, downloading.
  kAdmin = 8,  // Activating a vocabulary, dropping a database.
};
const char* RoleName(Role role);

// Tokens and their roles, read from a file with one token per line:
//   <token> <role>[,<role>...]      roles: read, write, train, admin
// Blank lines and lines starting with '#' are ignored.
class TokenTable {
 public:
  // Throws Error (kNotFound/kIo, or kInvalidArgument naming the line). Warns
  // (spdlog) when the file is readable by group or others.
  static TokenTable Load(const std::string& path);
  // Parses the file's text; `source` names it in errors.
  static TokenTable Parse(const std::string& text, const std::string& source);
  // Bit set of roles, or nullopt for an unknown token. Constant time in the
  // secret: every token is compared in full (no early exit, no hash lookup).
  std::optional<unsigned> RolesOf(std::string_view token) const;
  std::size_t size() const { return roles_.size(); }

 private:
  std::vector<std::pair<std::string, unsigned>> roles_;
};

// Checks the "authorization: Bearer <token>" metadata of a call. Without a
// token table every call is allowed.
class Authorizer {
 public:
  explicit Authorizer(std::optional<TokenTable> tokens = std::nullopt)
      : tokens_(std::move(tokens)) {}
  // OK, UNAUTHENTICATED (no or unknown token) or PERMISSION_DENIED.
  grpc::Status Check(const grpc::ServerContextBase& context, Role role) const;
  // The token check alone, on the value of the "authorization" metadata
  // (nullptr: absent): OK or UNAUTHENTICATED. Used while the metadata arrives,
  // before the request body is read.
  grpc::Status Authenticate(const grpc::string_ref* authorization) const;
  bool enabled() const { return tokens_.has_value(); }

 private:
  std::optional<TokenTable> tokens_;
};

}  // namespace hbrb::server
