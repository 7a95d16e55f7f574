// Who may call what: the roles, the identity a call carries, and the one table of every RPC's
// allowed roles and scope (docs/security.md has it as a table). The table is data; checking a
// call against it (Authorize) is a pure function, so it is tested without a server.
#ifndef HYBRIDMAP_SERVICE_ACCESS_POLICY_H_
#define HYBRIDMAP_SERVICE_ACCESS_POLICY_H_

#include <cstdint>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"
#include "absl/types/span.h"

namespace hybridmap::service {

enum class Role : uint8_t { kRobot = 1, kOperator = 2, kAdmin = 4 };

// "robot" / "operator" / "admin"; INVALID_ARGUMENT for anything else.
absl::StatusOr<Role> ParseRole(absl::string_view name);
absl::string_view RoleName(Role role);

// The identity of one call, from its token (never from a request field).
struct Principal {
  std::string token_id;  // "bootstrap": the configured admin token; "anonymous": auth is off
  Role role = Role::kAdmin;
  std::string robot_id;           // role robot: the one robot id it may upload as
  std::vector<std::string> maps;  // the maps it may use; empty: every map
  bool MayUseMap(absl::string_view map_id) const;
};

// What a call is checked against besides its role.
enum class Scope : uint8_t {
  kNone,         // nothing more (listings the handler filters to the principal's maps)
  kMap,          // the request's map_id must be in the principal's maps
  kMapAndRobot,  // and a robot principal may only name its own robot id (ingest)
};

struct MethodRule {
  absl::string_view method;  // full gRPC method name, "/hybridmap.v1.Admin/CreateMap"
  uint8_t roles = 0;         // bit set of Role values
  Scope scope = Scope::kNone;
  bool audited = false;  // an admin action: recorded in the audit trail whatever its outcome
};

// Every method of hybridmap.v1 and of the reflection service, in one table. Methods not in it
// (health checking) need no token.
absl::Span<const MethodRule> MethodRules();
// The rule of `method`; null when the method needs no token.
const MethodRule* FindMethodRule(absl::string_view method);

// PERMISSION_DENIED (saying which role or scope is missing) unless `principal` may call `rule`'s
// method about `map_id` (and, for kMapAndRobot, as `robot_id`).
absl::Status Authorize(const Principal& principal, const MethodRule& rule, absl::string_view map_id,
                       absl::string_view robot_id);

}  // namespace hybridmap::service

#endif  // HYBRIDMAP_SERVICE_ACCESS_POLICY_H_
