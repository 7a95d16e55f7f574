#include "storage/sqlite/sqlite.h"

#include <sqlite3.h>

#include <utility>

#include "absl/strings/str_cat.h"
#include "storage/status_macros.h"

namespace hybridmap::storage {

absl::StatusCode StatusCodeFromSqlite(int result_code) {
  switch (result_code) {
    case SQLITE_CONSTRAINT_UNIQUE:
    case SQLITE_CONSTRAINT_PRIMARYKEY:
      return absl::StatusCode::kAlreadyExists;
    case SQLITE_CONSTRAINT_CHECK:
    case SQLITE_CONSTRAINT_NOTNULL:
      return absl::StatusCode::kInvalidArgument;
    default:
      break;
  }
  switch (result_code & 0xff) {
    case SQLITE_OK:
      return absl::StatusCode::kOk;
    case SQLITE_BUSY:
    case SQLITE_LOCKED:
    case SQLITE_IOERR:
    case SQLITE_CANTOPEN:
    case SQLITE_PROTOCOL:
      return absl::StatusCode::kUnavailable;
    case SQLITE_FULL:
    case SQLITE_NOMEM:
    case SQLITE_TOOBIG:
      return absl::StatusCode::kResourceExhausted;
    case SQLITE_MISMATCH:
      return absl::StatusCode::kInvalidArgument;
    case SQLITE_CONSTRAINT:
    case SQLITE_READONLY:
      return absl::StatusCode::kFailedPrecondition;
    case SQLITE_CORRUPT:
    case SQLITE_NOTADB:
      return absl::StatusCode::kDataLoss;
    case SQLITE_PERM:
    case SQLITE_AUTH:
      return absl::StatusCode::kPermissionDenied;
    case SQLITE_INTERRUPT:
      return absl::StatusCode::kCancelled;
    default:
      return absl::StatusCode::kInternal;
  }
}

absl::Status StatusFromSqlite(int result_code, absl::string_view context,
                              absl::string_view message) {
  if (result_code == SQLITE_OK || result_code == SQLITE_ROW || result_code == SQLITE_DONE) {
    return absl::OkStatus();
  }
  return absl::Status(StatusCodeFromSqlite(result_code),
                      absl::StrCat(context, ": ", message, " (", sqlite3_errstr(result_code),
                                   ", sqlite code ", result_code, ")"));
}

// ---------------------------------------------------------------------------------------------
// Statement

Statement::Statement(Statement&& other) noexcept
    : db_(std::exchange(other.db_, nullptr)), stmt_(std::exchange(other.stmt_, nullptr)) {}

Statement& Statement::operator=(Statement&& other) noexcept {
  if (this != &other) {
    sqlite3_finalize(stmt_);
    db_ = std::exchange(other.db_, nullptr);
    stmt_ = std::exchange(other.stmt_, nullptr);
  }
  return *this;
}

Statement::~Statement() { sqlite3_finalize(stmt_); }  // a no-op on nullptr

absl::Status Statement::Check(int result_code, absl::string_view what) const {
  if (result_code == SQLITE_OK) return absl::OkStatus();
  return StatusFromSqlite(result_code, absl::StrCat(what, " in `", sqlite3_sql(stmt_), "`"),
                          sqlite3_errmsg(db_));
}

absl::Status Statement::Bind(int index, int64_t value) {
  return Check(sqlite3_bind_int64(stmt_, index, value), absl::StrCat("binding ?", index));
}

absl::Status Statement::Bind(int index, double value) {
  return Check(sqlite3_bind_double(stmt_, index, value), absl::StrCat("binding ?", index));
}

absl::Status Statement::Bind(int index, absl::string_view text) {
  // A non-null pointer even for empty text, so that "" binds as '' and not as NULL.
  const char* data = text.data() != nullptr ? text.data() : "";
  return Check(sqlite3_bind_text64(stmt_, index, data, text.size(), SQLITE_TRANSIENT, SQLITE_UTF8),
               absl::StrCat("binding ?", index));
}

absl::Status Statement::Bind(int index, Blob blob) {
  const char* data = blob.bytes.data() != nullptr ? blob.bytes.data() : "";
  return Check(sqlite3_bind_blob64(stmt_, index, data, blob.bytes.size(), SQLITE_TRANSIENT),
               absl::StrCat("binding ?", index));
}

absl::Status Statement::BindNull(int index) {
  return Check(sqlite3_bind_null(stmt_, index), absl::StrCat("binding ?", index));
}

absl::StatusOr<bool> Statement::Step() {
  const int rc = sqlite3_step(stmt_);
  if (rc == SQLITE_ROW) return true;
  if (rc == SQLITE_DONE) return false;
  return Check(rc, "executing");
}

absl::Status Statement::Run() {
  STORAGE_ASSIGN_OR_RETURN(const bool has_row, Step());
  if (has_row) {
    return absl::InternalError(absl::StrCat("statement returned a row where none was expected: `",
                                            sqlite3_sql(stmt_), "`"));
  }
  return absl::OkStatus();
}

void Statement::Reset() {
  // sqlite3_reset repeats the last step's error, which was already reported by Step().
  sqlite3_reset(stmt_);
  sqlite3_clear_bindings(stmt_);
}

bool Statement::ColumnIsNull(int column) const {
  return sqlite3_column_type(stmt_, column) == SQLITE_NULL;
}

int64_t Statement::ColumnInt64(int column) const { return sqlite3_column_int64(stmt_, column); }

double Statement::ColumnDouble(int column) const { return sqlite3_column_double(stmt_, column); }

std::string Statement::ColumnText(int column) const {
  const unsigned char* text = sqlite3_column_text(stmt_, column);
  const int size = sqlite3_column_bytes(stmt_, column);
  if (text == nullptr) return std::string();
  return std::string(reinterpret_cast<const char*>(text), static_cast<size_t>(size));
}

std::string Statement::ColumnBlob(int column) const {
  const void* data = sqlite3_column_blob(stmt_, column);
  const int size = sqlite3_column_bytes(stmt_, column);
  if (data == nullptr) return std::string();
  return std::string(static_cast<const char*>(data), static_cast<size_t>(size));
}

// ---------------------------------------------------------------------------------------------
// Database

absl::StatusOr<std::unique_ptr<Database>> Database::Open(const std::string& path,
                                                         const OpenOptions& options) {
  int flags = SQLITE_OPEN_NOMUTEX | SQLITE_OPEN_EXRESCODE;
  if (options.read_only) {
    flags |= SQLITE_OPEN_READONLY;
  } else {
    flags |= SQLITE_OPEN_READWRITE;
    if (options.create) flags |= SQLITE_OPEN_CREATE;
  }
  sqlite3* db = nullptr;
  const int rc = sqlite3_open_v2(path.c_str(), &db, flags, nullptr);
  if (rc != SQLITE_OK) {
    const std::string message = db != nullptr ? sqlite3_errmsg(db) : sqlite3_errstr(rc);
    sqlite3_close(db);  // a handle is allocated even on most failures
    return StatusFromSqlite(rc, absl::StrCat("opening '", path, "'"), message);
  }
  sqlite3_extended_result_codes(db, 1);
  return std::unique_ptr<Database>(new Database(db, path));
}

Database::~Database() {
  cache_.clear();  // statements must be finalized before the connection closes
  sqlite3_close(db_);
}

absl::Status Database::Exec(absl::string_view sql) {
  const std::string owned(sql);
  char* error = nullptr;
  const int rc = sqlite3_exec(db_, owned.c_str(), nullptr, nullptr, &error);
  if (rc == SQLITE_OK) return absl::OkStatus();
  const std::string message = error != nullptr ? error : sqlite3_errmsg(db_);
  sqlite3_free(error);
  const absl::string_view head = sql.substr(0, 60);
  return StatusFromSqlite(
      rc, absl::StrCat("'", path_, "': executing `", head, sql.size() > head.size() ? "...`" : "`"),
      message);
}

absl::StatusOr<Statement> Database::Prepare(absl::string_view sql) {
  sqlite3_stmt* stmt = nullptr;
  const char* tail = nullptr;
  const int rc = sqlite3_prepare_v3(db_, sql.data(), static_cast<int>(sql.size()),
                                    SQLITE_PREPARE_PERSISTENT, &stmt, &tail);
  if (rc != SQLITE_OK) {
    sqlite3_finalize(stmt);
    return StatusFromSqlite(rc, absl::StrCat("'", path_, "': preparing `", sql, "`"),
                            sqlite3_errmsg(db_));
  }
  if (stmt == nullptr) {
    return absl::InvalidArgumentError(absl::StrCat("no SQL statement in `", sql, "`"));
  }
  Statement statement(db_, stmt);
  if (tail != nullptr &&
      absl::string_view(tail, sql.data() + sql.size() - tail).find_first_not_of(" \t\r\n;") !=
          absl::string_view::npos) {
    return absl::InvalidArgumentError(absl::StrCat("more than one SQL statement in `", sql, "`"));
  }
  return statement;
}

absl::StatusOr<Statement*> Database::Cached(absl::string_view sql) {
  auto it = cache_.find(std::string(sql));
  if (it == cache_.end()) {
    STORAGE_ASSIGN_OR_RETURN(Statement statement, Prepare(sql));
    it = cache_.emplace(std::string(sql), std::make_unique<Statement>(std::move(statement))).first;
  }
  it->second->Reset();
  return it->second.get();
}

absl::StatusOr<std::string> Database::QueryText(absl::string_view sql) {
  STORAGE_ASSIGN_OR_RETURN(Statement statement, Prepare(sql));
  STORAGE_ASSIGN_OR_RETURN(const bool has_row, statement.Step());
  if (!has_row) return absl::InternalError(absl::StrCat("no row from `", sql, "`"));
  return statement.ColumnText(0);
}

absl::StatusOr<int64_t> Database::QueryInt64(absl::string_view sql) {
  STORAGE_ASSIGN_OR_RETURN(Statement statement, Prepare(sql));
  STORAGE_ASSIGN_OR_RETURN(const bool has_row, statement.Step());
  if (!has_row) return absl::InternalError(absl::StrCat("no row from `", sql, "`"));
  return statement.ColumnInt64(0);
}

bool Database::InTransaction() const { return sqlite3_get_autocommit(db_) == 0; }

int64_t Database::LastInsertRowId() const { return sqlite3_last_insert_rowid(db_); }

int64_t Database::Changes() const { return sqlite3_changes64(db_); }

bool Database::ReadOnly() const { return sqlite3_db_readonly(db_, "main") == 1; }

// ---------------------------------------------------------------------------------------------
// Transaction

absl::StatusOr<Transaction> Transaction::Begin(Database* db, Mode mode) {
  STORAGE_ASSIGN_OR_RETURN(Statement * begin,
                           db->Cached(mode == Mode::kImmediate ? "BEGIN IMMEDIATE" : "BEGIN"));
  ScopedReset reset(begin);
  STORAGE_RETURN_IF_ERROR(begin->Run());
  return Transaction(db);
}

Transaction::Transaction(Transaction&& other) noexcept : db_(std::exchange(other.db_, nullptr)) {}

Transaction::~Transaction() {
  // SQLite may already have rolled back by itself (e.g. after SQLITE_FULL); then there is
  // nothing to undo. A failing ROLLBACK cannot be reported from a destructor; the connection
  // then stays in the transaction and the next BEGIN fails loudly.
  if (db_ == nullptr || !db_->InTransaction()) return;
  auto rollback = db_->Cached("ROLLBACK");
  if (rollback.ok()) {
    ScopedReset reset(*rollback);
    (*rollback)->Run().IgnoreError();
  }
}

absl::Status Transaction::Commit() {
  if (db_ == nullptr) return absl::FailedPreconditionError("transaction already finished");
  STORAGE_ASSIGN_OR_RETURN(Statement * commit, db_->Cached("COMMIT"));
  ScopedReset reset(commit);
  STORAGE_RETURN_IF_ERROR(commit->Run());
  db_ = nullptr;
  return absl::OkStatus();
}

}  // namespace hybridmap::storage
