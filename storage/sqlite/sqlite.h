// A thin RAII layer over the SQLite C API.
//
// Every SQLite return code is checked and turned into an absl::Status that carries sqlite's own
// message (see StatusFromSqlite for the code mapping). Values are only ever bound with `?`.
// Thread safety: none. A Database (and every Statement prepared on it) must be used by one thread
// at a time; callers serialise access (MapStore does it with a mutex). No exceptions are thrown.
#ifndef HYBRIDMAP_STORAGE_SQLITE_SQLITE_H_
#define HYBRIDMAP_STORAGE_SQLITE_SQLITE_H_

#include <cstdint>
#include <memory>
#include <string>
#include <type_traits>
#include <unordered_map>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"

struct sqlite3;
struct sqlite3_stmt;

namespace hybridmap::storage {

// Maps an SQLite (extended) result code to a status code:
//   BUSY, LOCKED, IOERR, CANTOPEN, PROTOCOL  -> UNAVAILABLE (retry later)
//   FULL, NOMEM, TOOBIG                      -> RESOURCE_EXHAUSTED
//   CONSTRAINT_UNIQUE, CONSTRAINT_PRIMARYKEY -> ALREADY_EXISTS
//   CONSTRAINT_CHECK, _NOTNULL, MISMATCH     -> INVALID_ARGUMENT
//   other CONSTRAINT (foreign key, ...), READONLY -> FAILED_PRECONDITION
//   CORRUPT, NOTADB                          -> DATA_LOSS
//   PERM, AUTH                               -> PERMISSION_DENIED
//   INTERRUPT                                -> CANCELLED
//   everything else                          -> INTERNAL
absl::StatusCode StatusCodeFromSqlite(int result_code);
// "<context>: <message> (<sqlite error name>, code N)" with the mapped status code.
absl::Status StatusFromSqlite(int result_code, absl::string_view context,
                              absl::string_view message);

// Wraps a byte string so that it binds as a BLOB rather than TEXT.
struct Blob {
  absl::string_view bytes;
};

class Statement {
 public:
  Statement(Statement&& other) noexcept;
  Statement& operator=(Statement&& other) noexcept;
  Statement(const Statement&) = delete;
  Statement& operator=(const Statement&) = delete;
  ~Statement();  // finalizes

  // Parameters are 1-based, as in sqlite3_bind_*. Text and blobs are copied (SQLITE_TRANSIENT).
  absl::Status Bind(int index, int64_t value);
  absl::Status Bind(int index, double value);
  absl::Status Bind(int index, absl::string_view text);
  absl::Status Bind(int index, const char* text) { return Bind(index, absl::string_view(text)); }
  absl::Status Bind(int index, const std::string& text) {
    return Bind(index, absl::string_view(text));
  }
  absl::Status Bind(int index, Blob blob);
  absl::Status BindNull(int index);
  // Any other integer type; an unsigned value above INT64_MAX is INVALID_ARGUMENT.
  template <typename T,
            typename = std::enable_if_t<std::is_integral_v<T> && !std::is_same_v<T, int64_t>>>
  absl::Status Bind(int index, T value) {
    if constexpr (std::is_unsigned_v<T> && sizeof(T) >= sizeof(int64_t)) {
      if (value > static_cast<T>(INT64_MAX)) {
        return absl::InvalidArgumentError("integer parameter above INT64_MAX");
      }
    }
    return Bind(index, static_cast<int64_t>(value));
  }
  // Binds the arguments to parameters 1, 2, ... in order; stops at the first error.
  template <typename... Args>
  absl::Status BindAll(const Args&... args) {
    absl::Status status;
    int index = 0;
    ((status.ok() ? (status = Bind(++index, args), 0) : 0), ...);
    return status;
  }

  // Advances; true when a row is available, false when the statement is done.
  absl::StatusOr<bool> Step();
  // Steps once and expects no row (INSERT, UPDATE, DDL).
  absl::Status Run();
  // Resets the statement and clears its bindings so it can be reused; releases its read snapshot.
  void Reset();

  // Column accessors for the current row; 0-based, as in sqlite3_column_*.
  bool ColumnIsNull(int column) const;
  int64_t ColumnInt64(int column) const;
  double ColumnDouble(int column) const;
  std::string ColumnText(int column) const;
  std::string ColumnBlob(int column) const;

 private:
  friend class Database;
  Statement(sqlite3* db, sqlite3_stmt* stmt) : db_(db), stmt_(stmt) {}
  absl::Status Check(int result_code, absl::string_view what) const;

  sqlite3* db_ = nullptr;
  sqlite3_stmt* stmt_ = nullptr;
};

// Resets a cached statement when it leaves scope, so that no statement keeps a read snapshot.
class ScopedReset {
 public:
  explicit ScopedReset(Statement* statement) : statement_(statement) {}
  ~ScopedReset() { statement_->Reset(); }
  ScopedReset(const ScopedReset&) = delete;
  ScopedReset& operator=(const ScopedReset&) = delete;

 private:
  Statement* statement_;
};

class Database {
 public:
  struct OpenOptions {
    bool read_only = false;
    bool create = true;  // ignored when read_only
  };
  static absl::StatusOr<std::unique_ptr<Database>> Open(const std::string& path,
                                                        const OpenOptions& options);
  ~Database();  // finalizes cached statements, then closes
  Database(const Database&) = delete;
  Database& operator=(const Database&) = delete;

  // Runs one or more statements without parameters (DDL, PRAGMAs, migration scripts).
  absl::Status Exec(absl::string_view sql);
  // Prepares a statement owned by the caller. The SQL must be one statement.
  absl::StatusOr<Statement> Prepare(absl::string_view sql);
  // Returns a statement prepared once per connection and kept until the Database closes, already
  // reset. Pair with ScopedReset. The pointer stays valid for the Database's lifetime.
  absl::StatusOr<Statement*> Cached(absl::string_view sql);
  // Runs a query returning one row with one column (e.g. "PRAGMA journal_mode").
  absl::StatusOr<std::string> QueryText(absl::string_view sql);
  absl::StatusOr<int64_t> QueryInt64(absl::string_view sql);

  bool InTransaction() const;
  int64_t LastInsertRowId() const;
  // Rows changed by the last INSERT, UPDATE or DELETE on this connection (sqlite3_changes64).
  int64_t Changes() const;
  // The file could only be opened for reading (sqlite3_db_readonly: its permissions, an
  // immutable attribute or a read-only mount), although it was asked for writing.
  bool ReadOnly() const;
  const std::string& path() const { return path_; }
  sqlite3* handle() const { return db_; }

 private:
  Database(sqlite3* db, std::string path) : db_(db), path_(std::move(path)) {}

  sqlite3* db_;
  std::string path_;
  std::unordered_map<std::string, std::unique_ptr<Statement>> cache_;
};

// A transaction that rolls back on destruction unless Commit() succeeded.
class Transaction {
 public:
  enum class Mode {
    kDeferred,   // BEGIN: takes a read snapshot at the first read (consistent multi-query reads)
    kImmediate,  // BEGIN IMMEDIATE: takes the write lock now (waits up to busy_timeout)
  };
  static absl::StatusOr<Transaction> Begin(Database* db, Mode mode);
  Transaction(Transaction&& other) noexcept;
  Transaction& operator=(Transaction&&) = delete;
  Transaction(const Transaction&) = delete;
  Transaction& operator=(const Transaction&) = delete;
  ~Transaction();

  // On failure the transaction is rolled back (by the destructor at the latest).
  absl::Status Commit();

 private:
  explicit Transaction(Database* db) : db_(db) {}
  Database* db_;  // null once committed or rolled back
};

}  // namespace hybridmap::storage

#endif  // HYBRIDMAP_STORAGE_SQLITE_SQLITE_H_
