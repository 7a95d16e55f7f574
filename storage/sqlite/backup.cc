// MapStore::BackupTo: SQLite's online backup API from a read-only connection of its own, in one
// step (one read transaction: a consistent snapshot, while WAL lets the writers go on).
#include <sqlite3.h>

#include <filesystem>
#include <system_error>

#include "absl/strings/str_cat.h"
#include "storage/sqlite/sqlite.h"
#include "storage/sqlite/sqlite_map_store.h"
#include "storage/sqlite/sqlite_map_store_impl.h"
#include "storage/status_macros.h"

namespace hybridmap::storage {
namespace {

// Copies every page of `source` into the new file `path`.
absl::Status CopyInto(sqlite3* source, const std::string& path) {
  sqlite3* dest = nullptr;
  int rc =
      sqlite3_open_v2(path.c_str(), &dest, SQLITE_OPEN_READWRITE | SQLITE_OPEN_CREATE, nullptr);
  if (rc == SQLITE_OK) {
    sqlite3_backup* backup = sqlite3_backup_init(dest, "main", source, "main");
    if (backup == nullptr) {
      rc = sqlite3_errcode(dest);
    } else {
      rc = sqlite3_backup_step(backup, -1);  // all pages, one read transaction
      const int finished = sqlite3_backup_finish(backup);
      if (rc == SQLITE_DONE) rc = finished;
    }
  }
  const std::string message = dest != nullptr ? sqlite3_errmsg(dest) : "out of memory";
  const int closed = sqlite3_close(dest);
  if (rc == SQLITE_OK) rc = closed;
  if (rc == SQLITE_OK) return absl::OkStatus();
  std::error_code ignored;
  std::filesystem::remove(path, ignored);
  const std::string what = absl::StrCat("backup to ", path, " failed: ", message);
  return rc == SQLITE_BUSY || rc == SQLITE_LOCKED ? absl::UnavailableError(what)
                                                  : absl::InternalError(what);
}

}  // namespace

absl::Status SqliteMapStore::Impl::BackupTo(const std::string& path) const {
  std::error_code error;
  if (std::filesystem::exists(path, error)) {
    return absl::AlreadyExistsError(absl::StrCat("backup ", path, " already exists"));
  }
  Database::OpenOptions read_only;
  read_only.read_only = true;
  STORAGE_ASSIGN_OR_RETURN(std::unique_ptr<Database> source,
                           Database::Open(options_.path, read_only));
  sqlite3_busy_timeout(source->handle(), options_.busy_timeout_ms);
  return CopyInto(source->handle(), path);
}

absl::Status SqliteMapStore::BackupTo(const std::string& path) { return impl_->BackupTo(path); }

}  // namespace hybridmap::storage
