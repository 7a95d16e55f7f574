// A thin RAII layer over libpq for the PostgreSQL map store: one Connection (PGconn), Results
// read in binary, every value bound as a typed binary parameter ($1, $2, ...), statements
// prepared once per connection, SQLSTATEs mapped to absl::Status codes. Not thread-safe: the
// owner (PostgresMapStore) serialises calls on one Connection.
#ifndef HYBRIDMAP_STORAGE_POSTGRES_PG_H_
#define HYBRIDMAP_STORAGE_POSTGRES_PG_H_

#include <cstdint>
#include <deque>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"

struct pg_conn;
struct pg_result;

namespace hybridmap::storage::pg {

// Parameters of one statement, each sent in binary with its type (int8, float8, text, bytea,
// bool). The text and bytea values are copied.
class Params {
 public:
  Params& Int64(int64_t value);
  Params& Double(double value);
  Params& Text(absl::string_view value);
  Params& Bytes(absl::string_view value);
  Params& Bool(bool value);
  // SQL NULL typed int8.
  Params& NullInt64();

  int size() const { return static_cast<int>(types_.size()); }
  const std::vector<unsigned int>& types() const { return types_; }
  std::vector<const char*> values() const;
  const std::vector<int>& lengths() const { return lengths_; }
  const std::vector<int>& formats() const { return formats_; }

 private:
  Params& Add(unsigned int type, std::string bytes, bool null = false);
  std::deque<std::string> storage_;  // stable addresses
  std::vector<bool> null_;
  std::vector<unsigned int> types_;
  std::vector<int> lengths_;
  std::vector<int> formats_;
};

// A statement's result, in binary. Integer columns may be int2, int4 or int8; real ones float8.
class Result {
 public:
  Result() = default;
  explicit Result(pg_result* result);
  ~Result();
  Result(Result&& other) noexcept;
  Result& operator=(Result&& other) noexcept;
  Result(const Result&) = delete;
  Result& operator=(const Result&) = delete;

  int rows() const;
  bool IsNull(int row, int column) const;
  int64_t Int64(int row, int column) const;  // 0 for NULL
  double Double(int row, int column) const;
  bool Bool(int row, int column) const;
  std::string Text(int row, int column) const;  // text or bytea: the bytes
  // Rows changed by an INSERT / UPDATE / DELETE.
  int64_t Affected() const;

 private:
  pg_result* result_ = nullptr;
};

class Connection {
 public:
  // Connects with a libpq connection string or URI (postgres://...). UNAVAILABLE when the server
  // cannot be reached, PERMISSION_DENIED when it refuses the credentials.
  static absl::StatusOr<std::unique_ptr<Connection>> Open(const std::string& conninfo);
  ~Connection();
  Connection(const Connection&) = delete;
  Connection& operator=(const Connection&) = delete;

  // Runs one statement (prepared on first use and reused); `context` prefixes errors.
  //
  // A lost connection (server restart, terminated backend) is re-established, once, by the
  // first statement that finds it lost outside a Transaction, which then runs again: a call
  // between transactions does not see the loss. Inside a Transaction the loss fails the
  // statement (UNAVAILABLE) and the transaction; the next one reconnects.
  absl::StatusOr<Result> Run(const std::string& sql, const Params& params = Params(),
                             absl::string_view context = "");
  // Runs a script of several statements without parameters (migrations, BEGIN, COMMIT).
  absl::Status Exec(const std::string& sql, absl::string_view context = "");
  // Exec, and again after every reconnection (session settings such as SET ...).
  absl::Status Configure(const std::string& sql);
  bool in_transaction() const;
  bool in_transaction_failed() const;  // a statement of the open transaction failed

 private:
  friend class Transaction;
  explicit Connection(pg_conn* conn) : conn_(conn) {}
  absl::StatusOr<std::string> Prepared(const std::string& sql, const Params& params);
  absl::StatusOr<Result> RunOnce(const std::string& sql, const Params& params,
                                 absl::string_view context);
  // True when the connection was lost outside a transaction and is back (prepared statements
  // and session settings renewed).
  bool Reconnected();
  pg_conn* conn_;
  std::map<std::string, std::string> prepared_;  // SQL -> statement name
  std::vector<std::string> setup_;               // Configure()'s statements, in order
  bool transaction_open_ = false;                // a Transaction object is open
};

// BEGIN on construction (Begin), ROLLBACK in the destructor unless Commit() ran.
class Transaction {
 public:
  enum class Mode { kWrite, kSnapshot };  // READ COMMITTED; REPEATABLE READ READ ONLY
  static absl::StatusOr<std::unique_ptr<Transaction>> Begin(Connection* connection, Mode mode);
  ~Transaction();
  Transaction(const Transaction&) = delete;
  Transaction& operator=(const Transaction&) = delete;
  absl::Status Commit();

 private:
  explicit Transaction(Connection* connection) : connection_(connection) {}
  Connection* connection_;
  bool open_ = true;
};

// The status code of a SQLSTATE (e.g. "23505" → ALREADY_EXISTS).
absl::StatusCode StatusCodeFromSqlState(absl::string_view sqlstate);

}  // namespace hybridmap::storage::pg

#endif  // HYBRIDMAP_STORAGE_POSTGRES_PG_H_
