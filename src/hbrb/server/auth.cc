#include "hbrb/server/auth.h"

#include <spdlog/spdlog.h>
#include <sys/stat.h>

#include <sstream>

#include "hbrb/io/io.h"
#include "hbrb/util/error.h"

namespace hbrb::server {

const char* RoleName(Role role) {
  switch (role) {
    case Role::kRead:
      return "read";
    case Role::kWrite:
      return "write";
    case Role::kTrain:
      return "train";
    case Role::kAdmin:
      return "admin";
  }
  return "?";
}

namespace {

// Equality in time independent of where the strings differ.
bool ConstantTimeEquals(std::string_view a, std::string_view b) {
  unsigned char diff = a.size() == b.size() ? 0 : 1;
  const std::size_t n = a.size();
  for (std::size_t i = 0; i < n; ++i) {
    const unsigned char other = i < b.size() ? static_cast<unsigned char>(b[i]) : 0;
    diff |= static_cast<unsigned char>(static_cast<unsigned char>(a[i]) ^ other);
  }
  return diff == 0;
}

}  // namespace

TokenTable TokenTable::Load(const std::string& path) {
  struct stat info {};
  if (::stat(path.c_str(), &info) == 0 && (info.st_mode & (S_IRWXG | S_IRWXO)) != 0) {
    spdlog::warn("token file {} is accessible by group or others (mode {:04o}); chmod 600 it", path,
                 static_cast<unsigned>(info.st_mode & 07777));
  }
  const std::vector<std::uint8_t> bytes = ReadFileBytes(path);
  return Parse(std::string(bytes.begin(), bytes.end()), path);
}

TokenTable TokenTable::Parse(const std::string& text, const std::string& source) {
  TokenTable table;
  std::istringstream lines(text);
  std::string line;
  int line_number = 0;
  while (std::getline(lines, line)) {
    ++line_number;
    std::istringstream fields(line);
    std::string token, roles, extra;
    if (!(fields >> token) || token[0] == '#') continue;
    const std::string where = source + ":" + std::to_string(line_number);
    if (!(fields >> roles) || (fields >> extra)) {
      throw Error(ErrorCode::kInvalidArgument, where + ": expected '<token> <role>[,<role>...]'");
    }
    unsigned bits = 0;
    std::istringstream role_list(roles);
    std::string name;
    while (std::getline(role_list, name, ',')) {
      if (name == "read")
        bits |= static_cast<unsigned>(Role::kRead);
      else if (name == "write")
        bits |= static_cast<unsigned>(Role::kWrite);
      else if (name == "train")
        bits |= static_cast<unsigned>(Role::kTrain);
      else if (name == "admin")
        bits |= static_cast<unsigned>(Role::kAdmin);
      else {
        throw Error(ErrorCode::kInvalidArgument,
                    where + ": unknown role '" + name + "' (read, write, train, admin)");
      }
    }
    for (const auto& [known, known_bits] : table.roles_) {
      if (known == token) throw Error(ErrorCode::kInvalidArgument, where + ": token listed twice");
    }
    table.roles_.emplace_back(token, bits);
  }
  if (table.roles_.empty()) {
    throw Error(ErrorCode::kInvalidArgument, source + ": no tokens");
  }
  return table;
}

std::optional<unsigned> TokenTable::RolesOf(std::string_view token) const {
  std::optional<unsigned> found;
  for (const auto& [known, bits] : roles_) {  // Every token, no early exit.
    if (ConstantTimeEquals(known, token)) found = bits;
  }
  return found;
}

grpc::Status Authorizer::Authenticate(const grpc::string_ref* authorization) const {
  if (!tokens_.has_value()) return grpc::Status::OK;
  if (authorization == nullptr) {
    return grpc::Status(grpc::StatusCode::UNAUTHENTICATED,
                        "missing 'authorization: Bearer <token>' metadata");
  }
  const std::string_view value(authorization->data(), authorization->size());
  constexpr std::string_view kPrefix = "Bearer ";
  if (value.size() <= kPrefix.size() || value.substr(0, kPrefix.size()) != kPrefix) {
    return grpc::Status(grpc::StatusCode::UNAUTHENTICATED,
                        "authorization metadata must be 'Bearer <token>'");
  }
  if (!tokens_->RolesOf(value.substr(kPrefix.size())).has_value()) {
    return grpc::Status(grpc::StatusCode::UNAUTHENTICATED, "unknown token");
  }
  return grpc::Status::OK;
}

grpc::Status Authorizer::Check(const grpc::ServerContextBase& context, Role role) const {
  if (!tokens_.has_value()) return grpc::Status::OK;
  const auto& metadata = context.client_metadata();
  auto it = metadata.find("authorization");
  grpc::Status status = Authenticate(it == metadata.end() ? nullptr : &it->second);
  if (!status.ok()) return status;
  const std::string_view value(it->second.data(), it->second.size());
  const std::optional<unsigned> roles = tokens_->RolesOf(value.substr(7));
  const unsigned needed = static_cast<unsigned>(role);
  if (!roles.has_value() ||
      ((*roles & needed) == 0 && (*roles & static_cast<unsigned>(Role::kAdmin)) == 0)) {
    return grpc::Status(grpc::StatusCode::PERMISSION_DENIED,
                        std::string("token lacks the '") + RoleName(role) + "' role");
  }
  return grpc::Status::OK;
}

}  // namespace hbrb::server
