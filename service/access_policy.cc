#include "service/access_policy.h"

#include <algorithm>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"

namespace hybridmap::service {
namespace {

constexpr uint8_t kRobot = static_cast<uint8_t>(Role::kRobot);
constexpr uint8_t kOperator = static_cast<uint8_t>(Role::kOperator);
constexpr uint8_t kAdmin = static_cast<uint8_t>(Role::kAdmin);
constexpr uint8_t kReaders = kRobot | kOperator | kAdmin;

// The table. A robot ingests as itself into its maps and reads its maps; an operator reads its
// maps and adds models to them; an admin does everything.
constexpr MethodRule kRules[] = {
    {"/hybridmap.v1.Admin/CreateMap", kAdmin, Scope::kMap, true},
    {"/hybridmap.v1.Admin/ListMaps", kReaders, Scope::kNone, false},
    {"/hybridmap.v1.Admin/GetMapInfo", kReaders, Scope::kMap, false},
    {"/hybridmap.v1.Admin/CompactMap", kAdmin, Scope::kMap, true},
    {"/hybridmap.v1.Admin/UploadModel", kOperator | kAdmin, Scope::kMap, true},
    {"/hybridmap.v1.Admin/ListModels", kReaders, Scope::kMap, false},
    {"/hybridmap.v1.Admin/RebuildHybrid", kAdmin, Scope::kMap, true},
    {"/hybridmap.v1.Admin/Backup", kAdmin, Scope::kNone, true},
    {"/hybridmap.v1.Admin/CheckIntegrity", kAdmin, Scope::kNone, true},
    {"/hybridmap.v1.Admin/DeleteMap", kAdmin, Scope::kMap, true},
    // An empty map_id lists every map of the token's scope (the handler filters).
    {"/hybridmap.v1.Admin/ListSessions", kOperator | kAdmin, Scope::kMap, false},
    {"/hybridmap.v1.Ingest/StreamScans", kRobot | kAdmin, Scope::kMapAndRobot, false},
    {"/hybridmap.v1.Ingest/GetSessionState", kRobot | kAdmin, Scope::kMap, false},
    {"/hybridmap.v1.Query/ListTiles", kReaders, Scope::kMap, false},
    {"/hybridmap.v1.Query/ListTilesStream", kReaders, Scope::kMap, false},
    {"/hybridmap.v1.Query/GetTile", kReaders, Scope::kMap, false},
    {"/hybridmap.v1.Query/GetTiles", kReaders, Scope::kMap, false},
    {"/hybridmap.v1.Query/QueryRegion", kReaders, Scope::kMap, false},
    {"/hybridmap.v1.Query/GetDiff", kReaders, Scope::kMap, false},
    {"/hybridmap.v1.Query/GetDiffStream", kReaders, Scope::kMap, false},
    {"/hybridmap.v1.Query/WatchMap", kReaders, Scope::kMap, false},
    {"/hybridmap.v1.Query/GetOccupancyGrid", kReaders, Scope::kMap, false},
    {"/hybridmap.v1.Query/GetOccupancyGridStream", kReaders, Scope::kMap, false},
    {"/hybridmap.v1.Query/ListObjects", kReaders, Scope::kMap, false},
    {"/hybridmap.v1.Query/ListObjectsStream", kReaders, Scope::kMap, false},
    {"/hybridmap.v1.Query/GetModel", kReaders, Scope::kMap, false},
    {"/hybridmap.v1.Query/GetTrajectory", kReaders, Scope::kMap, false},
    {"/hybridmap.v1.Query/GetTrajectoryStream", kReaders, Scope::kMap, false},
    {"/hybridmap.v1.Query/Localize", kReaders, Scope::kMap, false},
    {"/hybridmap.v1.Access/CreateToken", kAdmin, Scope::kNone, true},
    {"/hybridmap.v1.Access/ListTokens", kAdmin, Scope::kNone, false},
    {"/hybridmap.v1.Access/RevokeToken", kAdmin, Scope::kNone, true},
    {"/hybridmap.v1.Access/ListAudit", kAdmin, Scope::kNone, false},
    // Server reflection tells what the server offers: any valid token.
    {"/grpc.reflection.v1alpha.ServerReflection/ServerReflectionInfo", kReaders, Scope::kNone,
     false},
};

std::string RolesOf(uint8_t roles) {
  std::vector<std::string> names;
  for (Role role : {Role::kRobot, Role::kOperator, Role::kAdmin}) {
    if (roles & static_cast<uint8_t>(role)) names.emplace_back(RoleName(role));
  }
  return absl::StrJoin(names, " or ");
}

}  // namespace

absl::StatusOr<Role> ParseRole(absl::string_view name) {
  if (name == "robot") return Role::kRobot;
  if (name == "operator") return Role::kOperator;
  if (name == "admin") return Role::kAdmin;
  return absl::InvalidArgumentError(
      absl::StrCat("role \"", name, "\" is not one of robot, operator, admin"));
}

absl::string_view RoleName(Role role) {
  switch (role) {
    case Role::kRobot:
      return "robot";
    case Role::kOperator:
      return "operator";
    case Role::kAdmin:
      return "admin";
  }
  return "unknown";
}

bool Principal::MayUseMap(absl::string_view map_id) const {
  return maps.empty() || std::find(maps.begin(), maps.end(), map_id) != maps.end();
}

absl::Span<const MethodRule> MethodRules() { return kRules; }

const MethodRule* FindMethodRule(absl::string_view method) {
  for (const MethodRule& rule : kRules) {
    if (rule.method == method) return &rule;
  }
  return nullptr;
}

absl::Status Authorize(const Principal& principal, const MethodRule& rule, absl::string_view map_id,
                       absl::string_view robot_id) {
  if ((rule.roles & static_cast<uint8_t>(principal.role)) == 0) {
    return absl::PermissionDeniedError(absl::StrCat("token ", principal.token_id, " has role ",
                                                    RoleName(principal.role), "; ", rule.method,
                                                    " needs ", RolesOf(rule.roles)));
  }
  if (rule.scope == Scope::kNone) return absl::OkStatus();
  if (!principal.MayUseMap(map_id)) {
    return absl::PermissionDeniedError(
        absl::StrCat("token ", principal.token_id, " may not use map \"", map_id,
                     "\" (its maps: ", absl::StrJoin(principal.maps, ","), ")"));
  }
  if (rule.scope == Scope::kMapAndRobot && principal.role == Role::kRobot &&
      robot_id != principal.robot_id) {
    return absl::PermissionDeniedError(absl::StrCat("token ", principal.token_id, " is robot \"",
                                                    principal.robot_id,
                                                    "\"; it may not upload as \"", robot_id, "\""));
  }
  return absl::OkStatus();
}

}  // namespace hybridmap::service
