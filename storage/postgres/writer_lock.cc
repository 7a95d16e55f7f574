#include "storage/postgres/writer_lock.h"

#include <utility>

#include "absl/strings/str_cat.h"
#include "storage/postgres/pg.h"
#include "storage/status_macros.h"

namespace hybridmap::storage {
namespace {

// The advisory lock's key: "hmwr" in ASCII (the migration lock is "hmap").
constexpr int64_t kWriterLockKey = 0x686d7772;

}  // namespace

absl::StatusOr<std::unique_ptr<PostgresWriterLock>> PostgresWriterLock::Acquire(
    const std::string& conninfo) {
  STORAGE_ASSIGN_OR_RETURN(std::unique_ptr<pg::Connection> connection,
                           pg::Connection::Open(conninfo));
  STORAGE_ASSIGN_OR_RETURN(
      const pg::Result taken,
      connection->Run("SELECT pg_try_advisory_lock($1)", pg::Params().Int64(kWriterLockKey),
                      "taking the writer lock"));
  if (!taken.Bool(0, 0)) {
    STORAGE_ASSIGN_OR_RETURN(
        const pg::Result holder,
        connection->Run("SELECT pid FROM pg_locks WHERE locktype = 'advisory' AND granted AND "
                        "((classid::bigint << 32) | objid::bigint) = $1",
                        pg::Params().Int64(kWriterLockKey)));
    return absl::FailedPreconditionError(absl::StrCat(
        "another hybridmapd writes this PostgreSQL database (its connection's backend pid ",
        holder.rows() > 0 ? absl::StrCat(holder.Int64(0, 0)) : std::string("unknown"),
        "); one writer process per database"));
  }
  return std::unique_ptr<PostgresWriterLock>(new PostgresWriterLock(std::move(connection)));
}

PostgresWriterLock::PostgresWriterLock(std::unique_ptr<pg::Connection> connection)
    : connection_(std::move(connection)) {}
PostgresWriterLock::~PostgresWriterLock() = default;

}  // namespace hybridmap::storage
