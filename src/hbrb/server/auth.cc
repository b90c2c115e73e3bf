#include "hbrb/server/auth.h"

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

TokenTable TokenTable::Load(const std::string& path) {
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
    if (!table.roles_.emplace(token, bits).second) {
      throw Error(ErrorCode::kInvalidArgument, where + ": token listed twice");
    }
  }
  if (table.roles_.empty()) {
    throw Error(ErrorCode::kInvalidArgument, source + ": no tokens");
  }
  return table;
}

std::optional<unsigned> TokenTable::RolesOf(const std::string& token) const {
  auto it = roles_.find(token);
  if (it == roles_.end()) return std::nullopt;
  return it->second;
}

grpc::Status Authorizer::Check(const grpc::ServerContextBase& context, Role role) const {
  if (!tokens_.has_value()) return grpc::Status::OK;
  const auto& metadata = context.client_metadata();
  auto it = metadata.find("authorization");
  if (it == metadata.end()) {
    return grpc::Status(grpc::StatusCode::UNAUTHENTICATED,
                        "missing 'authorization: Bearer <token>' metadata");
  }
  const std::string value(it->second.data(), it->second.size());
  constexpr std::string_view kPrefix = "Bearer ";
  if (value.size() <= kPrefix.size() || value.compare(0, kPrefix.size(), kPrefix) != 0) {
    return grpc::Status(grpc::StatusCode::UNAUTHENTICATED,
                        "authorization metadata must be 'Bearer <token>'");
  }
  const std::optional<unsigned> roles = tokens_->RolesOf(value.substr(kPrefix.size()));
  if (!roles.has_value()) {
    return grpc::Status(grpc::StatusCode::UNAUTHENTICATED, "unknown token");
  }
  const unsigned needed = static_cast<unsigned>(role);
  if ((*roles & needed) == 0 && (*roles & static_cast<unsigned>(Role::kAdmin)) == 0) {
    return grpc::Status(grpc::StatusCode::PERMISSION_DENIED,
                        std::string("token lacks the '") + RoleName(role) + "' role");
  }
  return grpc::Status::OK;
}

}  // namespace hbrb::server
