// One writer process per database: an exclusive advisory lock (flock) on "<db>.lock", held for
// the life of the returned object. SQLite's own locking serialises transactions, not processes:
// two hybridmapd on one file would both run a writer per map and interleave their versions.
#ifndef HYBRIDMAP_STORAGE_SQLITE_PROCESS_LOCK_H_
#define HYBRIDMAP_STORAGE_SQLITE_PROCESS_LOCK_H_

#include <memory>
#include <string>

#include "absl/status/statusor.h"

namespace hybridmap::storage {

class ProcessLock {
 public:
  // Takes the lock of `db_path` (creating the lock file) and writes this process's pid into it.
  // FAILED_PRECONDITION naming the holder's pid when another process (or another ProcessLock of
  // this one) holds it; UNAVAILABLE when the lock file cannot be created. ":memory:" needs none.
  static absl::StatusOr<std::unique_ptr<ProcessLock>> Acquire(const std::string& db_path);
  ~ProcessLock();  // releases it
  ProcessLock(const ProcessLock&) = delete;
  ProcessLock& operator=(const ProcessLock&) = delete;

  const std::string& path() const { return path_; }

 private:
  ProcessLock(std::string path, int fd) : path_(std::move(path)), fd_(fd) {}
  const std::string path_;
  const int fd_;
};

}  // namespace hybridmap::storage

#endif  // HYBRIDMAP_STORAGE_SQLITE_PROCESS_LOCK_H_
