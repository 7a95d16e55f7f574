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
#include <vector>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"
#include "core/file_io.h"

namespace hybridmap::storage::testing {
namespace {

constexpr char kSuperuser[] = "hybridmap";
constexpr char kUnprivilegedUser[] = "nobody";
constexpr int kSocketPort = 5432;                 // names the socket file only: no TCP listener
constexpr char kRunuser[] = "/usr/sbin/runuser";  // util-linux: root runs the server as nobody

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

// An argv for execv, built before fork (the child of a threaded process may not allocate).
class Argv {
 public:
  explicit Argv(std::vector<std::string> args) : args_(std::move(args)) {
    for (std::string& arg : args_) pointers_.push_back(arg.data());
    pointers_.push_back(nullptr);
  }
  char* const* get() const { return pointers_.data(); }

 private:
  std::vector<std::string> args_;
  std::vector<char*> pointers_;
};

// argv run as kUnprivilegedUser when we are root (PostgreSQL refuses to run as root).
std::vector<std::string> AsServerUser(std::vector<std::string> argv) {
  if (geteuid() == 0) argv.insert(argv.begin(), {kRunuser, "-u", kUnprivilegedUser, "--"});
  return argv;
}

// Runs argv[0] (an absolute path) in `cwd`, its output appended to `log_fd` (-1: inherited), and
// waits; its exit code, -1 when it did not exit normally. Only async-signal-safe calls after fork.
int RunArgv(const Argv& argv, const char* cwd, int log_fd) {
  const pid_t pid = fork();
  if (pid < 0) return -1;
  if (pid == 0) {
    if (log_fd >= 0) {
      dup2(log_fd, STDOUT_FILENO);
      dup2(log_fd, STDERR_FILENO);
    }
    if (chdir(cwd) != 0) _exit(126);
    execv(argv.get()[0], argv.get());
    _exit(127);
  }
  int status = 0;
  if (waitpid(pid, &status, 0) != pid) return -1;
  return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
}

// Runs argv as the server's user with its output appended to `log`; its exit code.
int Run(std::vector<std::string> argv, const std::string& cwd, const std::string& log) {
  const Argv prepared(AsServerUser(std::move(argv)));
  const int fd = open(log.c_str(), O_WRONLY | O_CREAT | O_APPEND | O_CLOEXEC, 0644);
  const int code = RunArgv(prepared, cwd.c_str(), fd);
  if (fd >= 0) close(fd);
  return code;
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
  if (geteuid() == 0 && access(kRunuser, X_OK) != 0) {
    return absl::UnavailableError(
        absl::StrCat("running as root, the PostgreSQL server must run as ", kUnprivilegedUser,
                     " through ", kRunuser, ", which is missing"));
  }
  // Short and in /tmp: a Unix socket path has at most 107 bytes.
  std::string pattern = "/tmp/hmpg_XXXXXX";
  if (mkdtemp(pattern.data()) == nullptr || chmod(pattern.c_str(), 0755) != 0) {
    return absl::UnavailableError("cannot make a temporary directory for PostgreSQL");
  }
  std::unique_ptr<PostgresServer> server(new PostgresServer(pattern, bindir));
  server->StartWatchdog();
  const auto start = std::chrono::steady_clock::now();
  if (absl::Status s = server->Boot(); !s.ok()) return s;
  server->startup_ms_ =
      std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start).count();
  return server;
}

void PostgresServer::StartWatchdog() {
  int fds[2];
  if (pipe2(fds, O_CLOEXEC) != 0) return;  // no watchdog: only a crash would leak the server
  const Argv stop(
      AsServerUser({bindir_ + "/pg_ctl", "-D", dir_ + "/data", "-m", "immediate", "-w", "stop"}));
  const Argv remove({"/bin/rm", "-rf", dir_});
  const std::string pid_file = dir_ + "/data/postmaster.pid";
  const int devnull = open("/dev/null", O_RDWR | O_CLOEXEC);
  const pid_t pid = fork();
  if (pid == 0) {
    close(fds[1]);
    setsid();  // outlives a kill of the test's process group (ctest, timeout, a job runner)
    if (devnull >= 0) {  // holds none of the test's output open (ctest waits for it)
      dup2(devnull, STDIN_FILENO);
      dup2(devnull, STDOUT_FILENO);
      dup2(devnull, STDERR_FILENO);
    }
    char byte;
    while (read(fds[0], &byte, 1) > 0) {
    }
    // EOF: this process ended, however it ended. Stop what it left running, remove the rest.
    if (access(pid_file.c_str(), F_OK) == 0) RunArgv(stop, "/", -1);
    RunArgv(remove, "/", -1);
    _exit(0);
  }
  close(fds[0]);
  if (devnull >= 0) close(devnull);
  if (pid < 0) {
    close(fds[1]);
    return;
  }
  watchdog_pid_ = pid;
  watchdog_fd_ = fds[1];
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
    return absl::UnavailableError(
        absl::StrCat("initdb failed: ", core::ReadFile(log).value_or("")));
  }
  const std::string server_options =
      absl::StrCat("-c listen_addresses='' -c unix_socket_directories=", run, " -p ", kSocketPort,
                   " -c fsync=off -c full_page_writes=off -c max_connections=200");
  if (Run({bindir_ + "/pg_ctl", "-D", data, "-w", "-t", "60", "-l", server_log, "-o",
           server_options, "start"},
          run, log) != 0) {
    return absl::UnavailableError(
        absl::StrCat("the PostgreSQL server did not start: ", core::ReadFile(log).value_or(""),
                     core::ReadFile(server_log).value_or("")));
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
  if (watchdog_pid_ > 0) {
    close(watchdog_fd_);  // the watchdog finds nothing left to do
    waitpid(watchdog_pid_, nullptr, 0);
  }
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
