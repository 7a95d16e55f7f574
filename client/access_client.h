// The admin's calls of hybridmap.v1.Access (proto/hybridmap/v1/access.proto): tokens and the
// audit trail, and Admin.Backup, as plain structs. Deadlines and status translation as
// client::Client.
#ifndef HYBRIDMAP_CLIENT_ACCESS_CLIENT_H_
#define HYBRIDMAP_CLIENT_ACCESS_CLIENT_H_

#include <chrono>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "client/client.h"

namespace hybridmap::client {

struct TokenInfo {
  std::string token_id;
  std::string role;
  std::string robot_id;
  std::vector<std::string> maps;  // empty: every map
  std::string created_by;
  int64_t created_ns = 0;  // server clock, ns since the epoch; 0: never / not yet
  int64_t expires_ns = 0;
  int64_t revoked_ns = 0;
  int64_t last_used_ns = 0;
};

struct TokenRequest {
  std::string role;  // robot, operator, admin
  std::string robot_id;
  std::vector<std::string> maps;
  int64_t expires_in_s = 0;  // 0: never
};

struct NewToken {
  TokenInfo info;
  std::string token;  // shown once
};

struct AuditEntry {
  int64_t at_ns = 0;
  std::string principal;
  std::string method;
  std::string target;
  std::string peer;
  int code = 0;  // gRPC status code
  std::string message;
};

struct BackupInfo {
  std::string path;  // on the server's file system
  uint64_t bytes = 0;
  int64_t duration_ms = 0;
};

// What Admin.CheckIntegrity found.
struct IntegrityReport {
  bool ok = false;
  std::vector<std::string> problems;  // one line per problem; empty when ok
  int64_t duration_ms = 0;
};

// What Admin.DeleteMap removed.
struct MapDeletion {
  uint64_t sessions = 0;
  uint64_t scans = 0;
  uint64_t versions = 0;
  uint64_t tile_rows = 0;
  uint64_t models = 0;
  uint64_t open_streams = 0;   // streams that had the map open (ended: forced)
  uint64_t pending_scans = 0;  // scans that were awaiting registration
};

// One upload session (Admin.ListSessions).
struct SessionSummary {
  std::string map_id;
  std::string session_id;
  std::string robot_id;
  bool open = false;  // an ingest stream uploads to it now
  uint64_t scans = 0;
  uint64_t registered = 0;
  uint64_t unregistered = 0;
  uint64_t pending = 0;
  uint64_t last_seq = 0;
  int64_t first_stamp_ns = 0;  // sensor time stamps
  int64_t last_stamp_ns = 0;
};

class AccessClient {
 public:
  explicit AccessClient(std::shared_ptr<grpc::Channel> channel, ClientOptions options = {});
  ~AccessClient();
  AccessClient(const AccessClient&) = delete;
  AccessClient& operator=(const AccessClient&) = delete;

  absl::StatusOr<NewToken> CreateToken(const TokenRequest& request);
  absl::StatusOr<std::vector<TokenInfo>> ListTokens();
  // NOT_FOUND for an unknown id.
  absl::StatusOr<TokenInfo> RevokeToken(const std::string& token_id);
  // Rows at or after since_ns (0: all kept), the newest max_rows (0: 1000), oldest first.
  absl::StatusOr<std::vector<AuditEntry>> ListAudit(int64_t since_ns, uint32_t max_rows);
  // Admin.Backup: a consistent copy of the whole database named `name` in the server's backup
  // directory. ALREADY_EXISTS when taken.
  absl::StatusOr<BackupInfo> Backup(const std::string& name);
  // Admin.CheckIntegrity: the database's full consistency check (reads the whole file).
  absl::StatusOr<IntegrityReport> CheckIntegrity();
  // Admin.DeleteMap (admin.proto for the codes): the map and everything of it.
  absl::StatusOr<MapDeletion> DeleteMap(const std::string& map_id, bool force);
  // Admin.ListSessions of one map (or every map the token may read: `map_id` empty), every page.
  absl::StatusOr<std::vector<SessionSummary>> ListSessions(const std::string& map_id,
                                                           uint32_t page_sessions = 0);

 private:
  struct Stub;
  const ClientOptions options_;
  std::unique_ptr<Stub> stub_;
};

}  // namespace hybridmap::client

#endif  // HYBRIDMAP_CLIENT_ACCESS_CLIENT_H_
