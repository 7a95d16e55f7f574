// `hybridmap admin token create|list|revoke`, `admin audit`, `admin backup`, `admin check`,
// `admin delete-map`, `admin sessions`, and the connection
// options every command shares (--token, --tls-ca, --tls-cert, --tls-key): docs/security.md.
#include <chrono>
#include <cstdlib>
#include <iostream>
#include <memory>
#include <string>
#include <vector>

#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"
#include "absl/strings/str_split.h"
#include "cli/cli_common.h"
#include "cli/commands.h"
#include "client/access_client.h"
#include "client/connection.h"

namespace hybridmap::cli {
namespace {

struct AdminArgs {
  std::string server;
  std::string role;
  std::string robot;
  std::string maps;     // comma-separated
  std::string expires;  // e.g. 30d
  std::string token_id;
  std::string since;  // e.g. 1h
  std::string backup_name;
  uint32_t max_rows = 0;
  std::string map;  // delete-map, sessions --map
  bool force = false;
};

// "30d", "12h", "15m", "45s" → seconds. INVALID_ARGUMENT otherwise.
absl::StatusOr<int64_t> ParseDurationS(const std::string& text, absl::string_view option) {
  int64_t value = 0;
  const char unit = text.empty() ? '\0' : text.back();
  const int64_t scale = unit == 'd' ? 86400 : unit == 'h' ? 3600 : unit == 'm' ? 60 : unit == 's';
  if (scale == 0 || !absl::SimpleAtoi(text.substr(0, text.size() - 1), &value) || value <= 0) {
    return absl::InvalidArgumentError(
        absl::StrCat(option, " \"", text, "\" is not a duration such as 30d, 12h, 15m or 45s"));
  }
  return value * scale;
}

int64_t NowNs() {
  return std::chrono::duration_cast<std::chrono::nanoseconds>(
             std::chrono::system_clock::now().time_since_epoch())
      .count();
}

std::string TimeOrDash(int64_t ns) { return ns == 0 ? "-" : FormatTimeNs(ns); }

void CreateToken(const AdminArgs& args) {
  client::TokenRequest request;
  request.role = args.role;
  request.robot_id = args.robot;
  if (!args.maps.empty()) request.maps = absl::StrSplit(args.maps, ',');
  for (const std::string& map : request.maps) {
    if (absl::Status s = CheckId("map id", map, false); !s.ok()) Fail(s, kExitBadArguments);
  }
  if (!args.expires.empty()) {
    absl::StatusOr<int64_t> seconds = ParseDurationS(args.expires, "--expires");
    if (!seconds.ok()) Fail(seconds.status(), kExitBadArguments);
    request.expires_in_s = *seconds;
  }
  client::AccessClient access(client::CreateChannel(args.server));
  absl::StatusOr<client::NewToken> made = access.CreateToken(request);
  if (!made.ok()) Fail(made.status(), kExitFailure);
  // The token alone on stdout (for scripts); what it is on stderr. It is not shown again.
  std::cout << made->token << "\n";
  std::cerr << "token " << made->info.token_id << ": role " << made->info.role
            << (made->info.robot_id.empty() ? "" : ", robot " + made->info.robot_id) << ", maps "
            << (made->info.maps.empty() ? "all" : absl::StrJoin(made->info.maps, ","))
            << ", expires " << TimeOrDash(made->info.expires_ns)
            << ". Keep it secret: the server keeps only its hash and cannot show it again.\n";
}

void ListTokens(const AdminArgs& args) {
  client::AccessClient access(client::CreateChannel(args.server));
  absl::StatusOr<std::vector<client::TokenInfo>> tokens = access.ListTokens();
  if (!tokens.ok()) Fail(tokens.status(), kExitFailure);
  const int64_t now = NowNs();
  std::cout << "token_id\trole\trobot\tmaps\tstate\tcreated_by\tcreated\texpires\tlast_used\n";
  for (const client::TokenInfo& t : *tokens) {
    const char* state = t.revoked_ns != 0                            ? "revoked"
                        : (t.expires_ns != 0 && now >= t.expires_ns) ? "expired"
                                                                     : "active";
    std::cout << t.token_id << "\t" << t.role << "\t" << (t.robot_id.empty() ? "-" : t.robot_id)
              << "\t" << (t.maps.empty() ? "*" : absl::StrJoin(t.maps, ",")) << "\t" << state
              << "\t" << t.created_by << "\t" << TimeOrDash(t.created_ns) << "\t"
              << TimeOrDash(t.expires_ns) << "\t" << TimeOrDash(t.last_used_ns) << "\n";
  }
}

void RevokeToken(const AdminArgs& args) {
  client::AccessClient access(client::CreateChannel(args.server));
  absl::StatusOr<client::TokenInfo> revoked = access.RevokeToken(args.token_id);
  if (!revoked.ok()) Fail(revoked.status(), kExitFailure);
  std::cout << "revoked token " << revoked->token_id << " at " << TimeOrDash(revoked->revoked_ns)
            << "\n";
}

void ShowAudit(const AdminArgs& args) {
  int64_t since_ns = 0;
  if (!args.since.empty()) {
    absl::StatusOr<int64_t> seconds = ParseDurationS(args.since, "--since");
    if (!seconds.ok()) Fail(seconds.status(), kExitBadArguments);
    since_ns = NowNs() - *seconds * 1'000'000'000;
  }
  client::AccessClient access(client::CreateChannel(args.server));
  absl::StatusOr<std::vector<client::AuditEntry>> rows = access.ListAudit(since_ns, args.max_rows);
  if (!rows.ok()) Fail(rows.status(), kExitFailure);
  std::cout << "time\tprincipal\tmethod\ttarget\tpeer\tcode\tmessage\n";
  for (const client::AuditEntry& e : *rows) {
    std::cout << FormatTimeNs(e.at_ns) << "\t" << (e.principal.empty() ? "-" : e.principal) << "\t"
              << e.method << "\t" << (e.target.empty() ? "-" : e.target) << "\t" << e.peer << "\t"
              << e.code << "\t" << e.message << "\n";
  }
}

void Backup(const AdminArgs& args) {
  if (absl::Status s = CheckId("backup name", args.backup_name, false); !s.ok()) {
    Fail(s, kExitBadArguments);
  }
  client::AccessClient access(client::CreateChannel(args.server));
  absl::StatusOr<client::BackupInfo> backup = access.Backup(args.backup_name);
  if (!backup.ok()) Fail(backup.status(), kExitFailure);
  std::cout << "backup " << backup->path << ": " << FormatBytes(backup->bytes) << " in "
            << backup->duration_ms << " ms\n";
}

// Exit 1 when the check finds a problem (each printed), as when it cannot run.
void CheckIntegrity(const AdminArgs& args) {
  client::AccessClient access(client::CreateChannel(args.server));
  absl::StatusOr<client::IntegrityReport> report = access.CheckIntegrity();
  if (!report.ok()) Fail(report.status(), kExitFailure);
  if (report->ok) {
    std::cout << "integrity: ok (" << report->duration_ms << " ms)\n";
    return;
  }
  std::cout << "integrity: " << report->problems.size() << " problems (" << report->duration_ms
            << " ms)\n";
  for (const std::string& problem : report->problems) std::cout << "  " << problem << "\n";
  Fail(absl::DataLossError("the database is damaged: restore it from a backup (hybridmap admin "
                           "backup), or salvage it with `sqlite3 FILE .recover` (docs/storage.md)"),
       kExitFailure);
}

void DeleteMap(const AdminArgs& args) {
  if (absl::Status s = CheckId("map id", args.map, false); !s.ok()) Fail(s, kExitBadArguments);
  client::AccessClient access(client::CreateChannel(args.server));
  absl::StatusOr<client::MapDeletion> deleted = access.DeleteMap(args.map, args.force);
  if (!deleted.ok()) Fail(deleted.status(), kExitFailure);
  std::cout << "deleted map " << args.map << ": " << deleted->sessions << " sessions, "
            << deleted->scans << " scans, " << deleted->versions << " versions, "
            << deleted->tile_rows << " tile rows, " << deleted->models << " models";
  if (args.force) {
    std::cout << " (forced: " << deleted->open_streams << " open streams ended, "
              << deleted->pending_scans << " scans were awaiting registration)";
  }
  std::cout << "\n";
}

void ListSessions(const AdminArgs& args) {
  if (!args.map.empty()) {
    if (absl::Status s = CheckId("map id", args.map, false); !s.ok()) Fail(s, kExitBadArguments);
  }
  client::AccessClient access(client::CreateChannel(args.server));
  absl::StatusOr<std::vector<client::SessionSummary>> sessions = access.ListSessions(args.map);
  if (!sessions.ok()) Fail(sessions.status(), kExitFailure);
  std::cout << "map\tsession\trobot\tstate\tscans\tregistered\tunregistered\tpending\tfirst\t"
               "last\n";
  for (const client::SessionSummary& s : *sessions) {
    std::cout << s.map_id << "\t" << s.session_id << "\t" << s.robot_id << "\t"
              << (s.open ? "open" : "closed") << "\t" << s.scans << "\t" << s.registered << "\t"
              << s.unregistered << "\t" << s.pending << "\t" << TimeOrDash(s.first_stamp_ns) << "\t"
              << TimeOrDash(s.last_stamp_ns) << "\n";
  }
}

void AddMapCommands(CLI::App& admin, const std::shared_ptr<AdminArgs>& args) {
  CLI::App* remove = admin.add_subcommand(
      "delete-map", "delete a map and everything of it (refused while robots upload to it)");
  remove->add_option("map", args->map, "the map's id")->required();
  remove->add_flag("--force", args->force,
                   "delete although streams upload to it or scans await registration");
  AddServerOption(*remove, &args->server);
  remove->callback([args] { DeleteMap(*args); });
  CLI::App* sessions = admin.add_subcommand(
      "sessions", "upload sessions: robot, map, open or not, scans by registration state");
  sessions->add_option("--map", args->map, "only this map (default: every map of the token)");
  AddServerOption(*sessions, &args->server);
  sessions->callback([args] { ListSessions(*args); });
}

void AddTokenCommands(CLI::App& admin, const std::shared_ptr<AdminArgs>& args) {
  CLI::App* token = admin.add_subcommand("token", "access tokens (admin only)");
  token->require_subcommand(1);
  CLI::App* create = token->add_subcommand("create", "make a token; prints it once");
  create->add_option("--role", args->role, "robot | operator | admin")
      ->required()
      ->check(CLI::IsMember({"robot", "operator", "admin"}));
  create->add_option("--robot", args->robot, "role robot: the robot id it uploads as");
  create->add_option("--maps", args->maps, "comma-separated maps it may use (default: all)");
  create->add_option("--expires", args->expires, "lifetime, e.g. 30d, 12h (default: never)");
  AddServerOption(*create, &args->server);
  create->callback([args] { CreateToken(*args); });
  CLI::App* list = token->add_subcommand("list", "every token, never its secret");
  AddServerOption(*list, &args->server);
  list->callback([args] { ListTokens(*args); });
  CLI::App* revoke = token->add_subcommand("revoke", "revoke a token at once");
  revoke->add_option("token_id", args->token_id, "the token's id (token list)")->required();
  AddServerOption(*revoke, &args->server);
  revoke->callback([args] { RevokeToken(*args); });
}

// Sets the environment variable the client library reads (client/connection.h).
CLI::Option* AddEnvOption(CLI::App& app, const char* name, const char* env, const char* what) {
  return app.add_option_function<std::string>(
      name, [env](const std::string& value) { setenv(env, value.c_str(), 1); }, what);
}

}  // namespace

void AddAdminCommands(CLI::App& app) {
  auto args = std::make_shared<AdminArgs>();
  CLI::App* admin = app.add_subcommand("admin", "tokens and the audit trail (admin only)");
  admin->require_subcommand(1);
  AddTokenCommands(*admin, args);
  CLI::App* audit = admin->add_subcommand("audit", "admin actions and refused calls, oldest first");
  audit->add_option("--since", args->since, "only the last, e.g. 1h, 7d (default: all kept)");
  audit->add_option("--max", args->max_rows, "at most this many, the newest (default: 1000)");
  AddServerOption(*audit, &args->server);
  audit->callback([args] { ShowAudit(*args); });
  CLI::App* backup = admin->add_subcommand(
      "backup", "a consistent copy of the whole database, on the server, while it serves");
  backup->add_option("name", args->backup_name, "file name in the server's backup directory")
      ->required();
  AddServerOption(*backup, &args->server);
  backup->callback([args] { Backup(*args); });
  CLI::App* check = admin->add_subcommand(
      "check", "the database's full integrity check (PRAGMA integrity_check), while it serves");
  AddServerOption(*check, &args->server);
  check->callback([args] { CheckIntegrity(*args); });
  AddMapCommands(*admin, args);
}

void AddConnectionOptions(CLI::App& app) {
  // Options of the top-level app, accepted after the subcommand too (fallthrough).
  app.fallthrough();
  AddEnvOption(app, "--token", client::kTokenEnvVar,
               "bearer token for every call (default: $HYBRIDMAP_TOKEN; the variable keeps it out "
               "of the process list)");
  AddEnvOption(app, "--tls-ca", client::kTlsCaEnvVar,
               "PEM CA of the server's certificate: connect with TLS (default: $HYBRIDMAP_TLS_CA)")
      ->check(CLI::ExistingFile);
  AddEnvOption(app, "--tls-cert", client::kTlsCertEnvVar,
               "PEM client certificate, for mutual TLS (default: $HYBRIDMAP_TLS_CERT)")
      ->check(CLI::ExistingFile);
  AddEnvOption(app, "--tls-key", client::kTlsKeyEnvVar,
               "PEM key of --tls-cert (default: $HYBRIDMAP_TLS_KEY)")
      ->check(CLI::ExistingFile);
}

}  // namespace hybridmap::cli
