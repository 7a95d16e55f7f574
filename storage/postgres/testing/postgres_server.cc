#include "storage/postgres/testing/postgres_server.h"

#include <fcntl.h>
#include <libpq-fe.h>
#include <pwd.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <vector>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"

namespace hybridmap::storage::testing {
namespace {

constexpr char kSuperuser[] = "hybridmap";
constexpr char kUnprivilegedUser[] = "nobody";
constexpr int kSocketPort = 5432;  // names the socket file only: no TCP listener

// The directory holding initdb, pg_ctl and postgres; empty when none is installed.
std::string FindBinDir() {
  if (const char* env = std::getenv("HYBRIDMAP_PG_BINDIR"); env != nullptr && *env != '\0') {
    return env;
  }
  std::vector<std::string> found;
  std::error_code error;
  for (const auto& entry : std::filesystem::directory_iterator("/usr/lib/postgresql", error)) {
    if (std::filesystem::exists(entry.path() / "bin" / "initdb", error)) {
      found.push_back((entry.path() / "bin").string());
    }
  }
  std::sort(found.begin(), found.end());  // the newest major version last (two digits)
  return found.empty() ? std::string() : found.back();
}

// Runs argv (as kUnprivilegedUser when we are root) with output appended to `log`; its exit code.
int Run(std::vector<std::string> argv, const std::string& cwd, const std::string& log) {
  if (geteuid() == 0) argv.insert(argv.begin(), {"runuser", "-u", kUnprivilegedUser, "--"});
  const pid_t pid = fork();
  if (pid < 0) return -1;
  if (pid == 0) {
    const int fd = open(log.c_str(), O_WRONLY | O_CREAT | O_APPEND, 0644);
    if (fd >= 0) {
      dup2(fd, STDOUT_FILENO);
      dup2(fd, STDERR_FILENO);
    }
    if (chdir(cwd.c_str()) != 0) _exit(126);
    std::vector<char*> args;
    for (std::string& arg : argv) args.push_back(arg.data());
    args.push_back(nullptr);
    execvp(args[0], args.data());
    _exit(127);
  }
  int status = 0;
  if (waitpid(pid, &status, 0) != pid) return -1;
  return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
}

std::string ReadAll(const std::string& path) {
  std::ifstream in(path);
  std::stringstream text;
  text << in.rdbuf();
  return text.str();
}

// A directory owned by the user the server runs as.
bool MakeServerDir(const std::string& path) {
  if (mkdir(path.c_str(), 0700) != 0) return false;
  if (geteuid() != 0) return true;
  const passwd* user = getpwnam(kUnprivilegedUser);
  return user != nullptr && chown(path.c_str(), user->pw_uid, user->pw_gid) == 0;
}

}  // namespace

absl::StatusOr<std::unique_ptr<PostgresServer>> PostgresServer::Start() {
  const std::string bindir = FindBinDir();
  if (bindir.empty()) {
    return absl::UnavailableError(
        "PostgreSQL's server binaries are not installed (no /usr/lib/postgresql/*/bin/initdb; "
        "scripts/setup installs package postgresql, or set HYBRIDMAP_PG_BINDIR)");
  }
  // Short and in /tmp: a Unix socket path has at most 107 bytes.
  std::string pattern = "/tmp/hmpg_XXXXXX";
  if (mkdtemp(pattern.data()) == nullptr || chmod(pattern.c_str(), 0755) != 0) {
    return absl::UnavailableError("cannot make a temporary directory for PostgreSQL");
  }
  std::unique_ptr<PostgresServer> server(new PostgresServer(pattern, bindir));
  const auto start = std::chrono::steady_clock::now();
  if (absl::Status s = server->Boot(); !s.ok()) return s;
  server->startup_ms_ =
      std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start).count();
  return server;
}

absl::Status PostgresServer::Boot() {
  const std::string data = dir_ + "/data";
  const std::string run = dir_ + "/run";
  const std::string log = dir_ + "/commands.log";  // ours; the server writes its own
  const std::string server_log = run + "/postgres.log";
  if (!MakeServerDir(data) || !MakeServerDir(run)) {
    return absl::UnavailableError(absl::StrCat("cannot make the PostgreSQL directories in ", dir_,
                                               " for user ", kUnprivilegedUser));
  }
  if (Run({bindir_ + "/initdb", "-D", data, "-A", "trust", "-U", kSuperuser, "-E", "UTF8",
           "--locale=C", "--no-sync", "--no-instructions"},
          run, log) != 0) {
    return absl::UnavailableError(absl::StrCat("initdb failed: ", ReadAll(log)));
  }
  const std::string server_options =
      absl::StrCat("-c listen_addresses='' -c unix_socket_directories=", run, " -p ", kSocketPort,
                   " -c fsync=off -c full_page_writes=off -c max_connections=200");
  if (Run({bindir_ + "/pg_ctl", "-D", data, "-w", "-t", "60", "-l", server_log, "-o",
           server_options, "start"},
          run, log) != 0) {
    return absl::UnavailableError(
        absl::StrCat("the PostgreSQL server did not start: ", ReadAll(log), ReadAll(server_log)));
  }
  running_ = true;
  return absl::OkStatus();
}

PostgresServer::~PostgresServer() {
  if (running_) {
    Run({bindir_ + "/pg_ctl", "-D", dir_ + "/data", "-m", "immediate", "-w", "stop"}, dir_ + "/run",
        dir_ + "/commands.log");
  }
  std::error_code error;
  std::filesystem::remove_all(dir_, error);
}

PostgresServer* PostgresServer::Shared(std::string* why_not) {
  static absl::StatusOr<std::unique_ptr<PostgresServer>>* shared =
      new absl::StatusOr<std::unique_ptr<PostgresServer>>(Start());
  // Stopped at exit (a leaked server would outlive the test).
  static const bool registered = [] {
    std::atexit([] { shared->value().reset(); });
    return true;
  }();
  (void)registered;
  if (!shared->ok()) {
    *why_not = std::string(shared->status().message());
    return nullptr;
  }
  return shared->value().get();
}

std::string PostgresServer::ConnInfo(const std::string& database) const {
  return absl::StrCat("host=", dir_, "/run port=", kSocketPort, " user=", kSuperuser,
                      " dbname=", database);
}

std::string PostgresServer::Uri(const std::string& database) const {
  std::string host = dir_ + "/run";
  std::string escaped;
  for (char c : host) escaped += c == '/' ? std::string("%2F") : std::string(1, c);
  return absl::StrCat("postgresql://", kSuperuser, "@", escaped, ":", kSocketPort, "/", database);
}

absl::Status PostgresServer::Exec(const std::string& database, const std::string& sql) const {
  PGconn* conn = PQconnectdb(ConnInfo(database).c_str());
  absl::Status status = absl::OkStatus();
  if (PQstatus(conn) != CONNECTION_OK) {
    status = absl::UnavailableError(PQerrorMessage(conn));
  } else {
    PGresult* result = PQexec(conn, sql.c_str());
    const ExecStatusType code = PQresultStatus(result);
    if (code != PGRES_COMMAND_OK && code != PGRES_TUPLES_OK) {
      status = absl::InternalError(absl::StrCat(sql, ": ", PQresultErrorMessage(result)));
    }
    PQclear(result);
  }
  PQfinish(conn);
  return status;
}

absl::StatusOr<int64_t> PostgresServer::QueryInt64(const std::string& database,
                                                   const std::string& sql) const {
  PGconn* conn = PQconnectdb(ConnInfo(database).c_str());
  absl::StatusOr<int64_t> value = absl::UnavailableError(PQerrorMessage(conn));
  if (PQstatus(conn) == CONNECTION_OK) {
    PGresult* result = PQexec(conn, sql.c_str());
    if (PQresultStatus(result) == PGRES_TUPLES_OK && PQntuples(result) > 0) {
      value = std::strtoll(PQgetvalue(result, 0, 0), nullptr, 10);
    } else {
      value = absl::InternalError(absl::StrCat(sql, ": ", PQresultErrorMessage(result)));
    }
    PQclear(result);
  }
  PQfinish(conn);
  return value;
}

absl::StatusOr<std::string> PostgresServer::CreateDatabase(const std::string& name) {
  if (absl::Status s = Exec("postgres", absl::StrCat("CREATE DATABASE \"", name, "\"")); !s.ok()) {
    return s;
  }
  return ConnInfo(name);
}

}  // namespace hybridmap::storage::testing
