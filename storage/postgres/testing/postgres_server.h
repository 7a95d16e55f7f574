// Test support: a private PostgreSQL server started by the test itself. initdb and pg_ctl run in
// a new temporary directory (as `nobody` when the test runs as root: PostgreSQL refuses root),
// and the server listens only on a Unix socket in that directory (listen_addresses = '', so no
// TCP port at all; the port number only names the socket file). fsync is off: the tests check
// the store's semantics, not the disk's. Stopped (immediate) and removed when destroyed, and by a
// watchdog process when the test process dies without destroying it (crash, SIGKILL, timeout).
#ifndef HYBRIDMAP_STORAGE_POSTGRES_TESTING_POSTGRES_SERVER_H_
#define HYBRIDMAP_STORAGE_POSTGRES_TESTING_POSTGRES_SERVER_H_

#include <cstdint>
#include <memory>
#include <string>

#include "absl/status/status.h"
#include "absl/status/statusor.h"

namespace hybridmap::storage::testing {

class PostgresServer {
 public:
  // UNAVAILABLE, saying why, when PostgreSQL's server binaries are not installed
  // ($HYBRIDMAP_PG_BINDIR, else /usr/lib/postgresql/<N>/bin) or the server does not start.
  static absl::StatusOr<std::unique_ptr<PostgresServer>> Start();
  // One server per test process, started on first use (the initdb is the slow part, ~1 s);
  // nullptr with *why_not set when it cannot start.
  static PostgresServer* Shared(std::string* why_not);
  ~PostgresServer();
  PostgresServer(const PostgresServer&) = delete;
  PostgresServer& operator=(const PostgresServer&) = delete;

  // Creates a new empty database; returns its libpq connection string.
  absl::StatusOr<std::string> CreateDatabase(const std::string& name);
  std::string ConnInfo(const std::string& database) const;
  // The same as a URI, as `hybridmapd --store` takes it.
  std::string Uri(const std::string& database) const;
  // Out-of-band SQL for tests (bypassing the store): one statement, and one integer of its
  // first row.
  absl::Status Exec(const std::string& database, const std::string& sql) const;
  absl::StatusOr<int64_t> QueryInt64(const std::string& database, const std::string& sql) const;
  double startup_ms() const { return startup_ms_; }

 private:
  PostgresServer(std::string dir, std::string bindir)
      : dir_(std::move(dir)), bindir_(std::move(bindir)) {}
  absl::Status Boot();
  // Forks the watchdog: it waits for EOF on a pipe only this process holds open.
  void StartWatchdog();
  std::string dir_;
  std::string bindir_;
  bool running_ = false;
  double startup_ms_ = 0;
  int watchdog_pid_ = -1;
  int watchdog_fd_ = -1;
};

}  // namespace hybridmap::storage::testing

#endif  // HYBRIDMAP_STORAGE_POSTGRES_TESTING_POSTGRES_SERVER_H_
