// One writer process per PostgreSQL database: a session-level advisory lock held on a connection
// of its own for the life of the returned object (released by PostgreSQL when the process or its
// connection dies). The PostgreSQL counterpart of storage/sqlite/process_lock.h; several
// hybridmapd writing one database need per-map leases instead (issue 21, not yet). Limit: when
// the lock's connection is lost (the server restarts) the lock is gone and is not taken again
// until hybridmapd restarts; the per-map row locks still keep each commit whole.
#ifndef HYBRIDMAP_STORAGE_POSTGRES_WRITER_LOCK_H_
#define HYBRIDMAP_STORAGE_POSTGRES_WRITER_LOCK_H_

#include <memory>
#include <string>

#include "absl/status/statusor.h"

namespace hybridmap::storage {

namespace pg {
class Connection;
}  // namespace pg

class PostgresWriterLock {
 public:
  // FAILED_PRECONDITION naming the holder's backend pid when another connection holds it;
  // UNAVAILABLE when the server cannot be reached.
  static absl::StatusOr<std::unique_ptr<PostgresWriterLock>> Acquire(const std::string& conninfo);
  ~PostgresWriterLock();  // closes the connection, which releases the lock
  PostgresWriterLock(const PostgresWriterLock&) = delete;
  PostgresWriterLock& operator=(const PostgresWriterLock&) = delete;

 private:
  explicit PostgresWriterLock(std::unique_ptr<pg::Connection> connection);
  std::unique_ptr<pg::Connection> connection_;
};

}  // namespace hybridmap::storage

#endif  // HYBRIDMAP_STORAGE_POSTGRES_WRITER_LOCK_H_
