#include "storage/postgres/pg.h"

#include <libpq-fe.h>

#include <cstring>
#include <utility>

#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/strip.h"

namespace hybridmap::storage::pg {
namespace {

// Type OIDs (server/catalog/pg_type_d.h, stable across releases).
constexpr unsigned int kBoolOid = 16;
constexpr unsigned int kByteaOid = 17;
constexpr unsigned int kInt8Oid = 20;
constexpr unsigned int kTextOid = 25;
constexpr unsigned int kFloat8Oid = 701;
constexpr int kBinary = 1;

std::string BigEndian(uint64_t value, int bytes) {
  std::string out(static_cast<size_t>(bytes), '\0');
  for (int i = bytes - 1; i >= 0; --i) {
    out[static_cast<size_t>(i)] = static_cast<char>(value & 0xff);
    value >>= 8;
  }
  return out;
}

uint64_t FromBigEndian(const char* data, int bytes) {
  uint64_t value = 0;
  for (int i = 0; i < bytes; ++i) value = (value << 8) | static_cast<unsigned char>(data[i]);
  return value;
}

std::string Trimmed(const char* message) {
  return std::string(absl::StripTrailingAsciiWhitespace(message == nullptr ? "" : message));
}

// The status of a finished statement; OK for commands and rows.
absl::Status StatusOf(const PGresult* result, pg_conn* conn, absl::string_view context) {
  const ExecStatusType status = result == nullptr ? PGRES_FATAL_ERROR : PQresultStatus(result);
  if (status == PGRES_COMMAND_OK || status == PGRES_TUPLES_OK) return absl::OkStatus();
  const char* sqlstate = result != nullptr ? PQresultErrorField(result, PG_DIAG_SQLSTATE) : nullptr;
  const std::string message =
      Trimmed(result != nullptr ? PQresultErrorMessage(result) : PQerrorMessage(conn));
  absl::StatusCode code =
      sqlstate != nullptr ? StatusCodeFromSqlState(sqlstate) : absl::StatusCode::kUnavailable;
  if (PQstatus(conn) != CONNECTION_OK) code = absl::StatusCode::kUnavailable;
  return absl::Status(
      code, absl::StrCat(
                context.empty() ? "postgres" : context, ": ", message,
                sqlstate != nullptr ? absl::StrCat(" (SQLSTATE ", sqlstate, ")") : std::string()));
}

}  // namespace

absl::StatusCode StatusCodeFromSqlState(absl::string_view s) {
  if (s == "23505") return absl::StatusCode::kAlreadyExists;
  if (s == "23514" || s == "23502") return absl::StatusCode::kInvalidArgument;
  if (s == "23503" || s == "25006") return absl::StatusCode::kFailedPrecondition;
  if (s == "57014") return absl::StatusCode::kCancelled;
  if (s == "42501" || absl::StartsWith(s, "28")) return absl::StatusCode::kPermissionDenied;
  if (s == "40001" || s == "40P01" || s == "55P03" || absl::StartsWith(s, "08") ||
      absl::StartsWith(s, "57P")) {
    return absl::StatusCode::kUnavailable;
  }
  if (absl::StartsWith(s, "53") || s == "54000") return absl::StatusCode::kResourceExhausted;
  if (absl::StartsWith(s, "22")) return absl::StatusCode::kInvalidArgument;
  if (s == "XX001" || s == "XX002") return absl::StatusCode::kDataLoss;
  return absl::StatusCode::kInternal;
}

// ---- Params ----------------------------------------------------------------------------------

Params& Params::Add(unsigned int type, std::string bytes, bool null) {
  storage_.push_back(std::move(bytes));
  null_.push_back(null);
  types_.push_back(type);
  lengths_.push_back(static_cast<int>(storage_.back().size()));
  formats_.push_back(kBinary);
  return *this;
}

Params& Params::Int64(int64_t value) {
  return Add(kInt8Oid, BigEndian(static_cast<uint64_t>(value), 8));
}
Params& Params::Double(double value) {
  uint64_t bits = 0;
  std::memcpy(&bits, &value, sizeof(bits));
  return Add(kFloat8Oid, BigEndian(bits, 8));
}
Params& Params::Text(absl::string_view value) { return Add(kTextOid, std::string(value)); }
Params& Params::Bytes(absl::string_view value) { return Add(kByteaOid, std::string(value)); }
Params& Params::Bool(bool value) { return Add(kBoolOid, std::string(1, value ? '\1' : '\0')); }
Params& Params::NullInt64() { return Add(kInt8Oid, std::string(), true); }

std::vector<const char*> Params::values() const {
  std::vector<const char*> values;
  values.reserve(storage_.size());
  for (size_t i = 0; i < storage_.size(); ++i) {
    values.push_back(null_[i] ? nullptr : storage_[i].data());
  }
  return values;
}

// ---- Result ----------------------------------------------------------------------------------

Result::Result(pg_result* result) : result_(result) {}
Result::~Result() { PQclear(result_); }
Result::Result(Result&& other) noexcept : result_(std::exchange(other.result_, nullptr)) {}
Result& Result::operator=(Result&& other) noexcept {
  if (this != &other) {
    PQclear(result_);
    result_ = std::exchange(other.result_, nullptr);
  }
  return *this;
}

int Result::rows() const { return result_ == nullptr ? 0 : PQntuples(result_); }
bool Result::IsNull(int row, int column) const { return PQgetisnull(result_, row, column) != 0; }

int64_t Result::Int64(int row, int column) const {
  if (IsNull(row, column)) return 0;
  const int bytes = PQgetlength(result_, row, column);
  const uint64_t raw = FromBigEndian(PQgetvalue(result_, row, column), bytes);
  if (bytes == 2) return static_cast<int16_t>(raw);
  if (bytes == 4) return static_cast<int32_t>(raw);
  return static_cast<int64_t>(raw);
}

double Result::Double(int row, int column) const {
  if (IsNull(row, column)) return 0.0;
  const uint64_t bits = FromBigEndian(PQgetvalue(result_, row, column), 8);
  double value = 0;
  std::memcpy(&value, &bits, sizeof(value));
  return value;
}

bool Result::Bool(int row, int column) const {
  return !IsNull(row, column) && PQgetvalue(result_, row, column)[0] != 0;
}

std::string Result::Text(int row, int column) const {
  if (IsNull(row, column)) return std::string();
  return std::string(PQgetvalue(result_, row, column),
                     static_cast<size_t>(PQgetlength(result_, row, column)));
}

int64_t Result::Affected() const {
  const char* tuples = PQcmdTuples(result_);
  return tuples == nullptr || *tuples == '\0' ? 0 : std::strtoll(tuples, nullptr, 10);
}

// ---- Connection ------------------------------------------------------------------------------

absl::StatusOr<std::unique_ptr<Connection>> Connection::Open(const std::string& conninfo) {
  PGconn* conn = PQconnectdb(conninfo.c_str());
  if (conn == nullptr) return absl::ResourceExhaustedError("libpq: out of memory");
  if (PQstatus(conn) != CONNECTION_OK) {
    const std::string message = Trimmed(PQerrorMessage(conn));
    PQfinish(conn);
    const bool refused = absl::StrContains(message, "authentication failed") ||
                         absl::StrContains(message, "password");
    return absl::Status(
        refused ? absl::StatusCode::kPermissionDenied : absl::StatusCode::kUnavailable,
        absl::StrCat("cannot connect to PostgreSQL: ", message));
  }
  // Notices (e.g. "there is no transaction in progress") are not errors: not printed.
  PQsetNoticeProcessor(
      conn, [](void*, const char*) {}, nullptr);
  return std::unique_ptr<Connection>(new Connection(conn));
}

Connection::~Connection() { PQfinish(conn_); }

bool Connection::in_transaction() const { return PQtransactionStatus(conn_) != PQTRANS_IDLE; }
bool Connection::in_transaction_failed() const {
  return PQtransactionStatus(conn_) == PQTRANS_INERROR;
}

absl::StatusOr<std::string> Connection::Prepared(const std::string& sql, const Params& params) {
  auto it = prepared_.find(sql);
  if (it != prepared_.end()) return it->second;
  std::string name = absl::StrCat("hm", prepared_.size() + 1);
  PGresult* prepared =
      PQprepare(conn_, name.c_str(), sql.c_str(), params.size(), params.types().data());
  const absl::Status status = StatusOf(prepared, conn_, absl::StrCat("preparing `", sql, "`"));
  PQclear(prepared);
  if (!status.ok()) return status;
  prepared_.emplace(sql, name);
  return name;
}

bool Connection::Reconnected() {
  if (transaction_open_ || PQstatus(conn_) == CONNECTION_OK) return false;
  PQreset(conn_);
  if (PQstatus(conn_) != CONNECTION_OK) return false;
  prepared_.clear();  // the server forgot them with the session
  for (const std::string& sql : setup_) {
    PGresult* result = PQexec(conn_, sql.c_str());
    const bool ok = PQresultStatus(result) == PGRES_COMMAND_OK;
    PQclear(result);
    if (!ok) return false;
  }
  return true;
}

absl::Status Connection::Configure(const std::string& sql) {
  setup_.push_back(sql);
  return Exec(sql, "configuring the connection");
}

absl::StatusOr<Result> Connection::Run(const std::string& sql, const Params& params,
                                       absl::string_view context) {
  absl::StatusOr<Result> result = RunOnce(sql, params, context);
  if (!result.ok() && Reconnected()) result = RunOnce(sql, params, context);
  return result;
}

absl::StatusOr<Result> Connection::RunOnce(const std::string& sql, const Params& params,
                                           absl::string_view context) {
  absl::StatusOr<std::string> name = Prepared(sql, params);
  if (!name.ok()) return name.status();
  const std::vector<const char*> values = params.values();
  PGresult* result = PQexecPrepared(conn_, name->c_str(), params.size(), values.data(),
                                    params.lengths().data(), params.formats().data(), kBinary);
  const absl::Status status = StatusOf(result, conn_, context);
  if (!status.ok()) {
    PQclear(result);
    return status;
  }
  return Result(result);
}

absl::Status Connection::Exec(const std::string& sql, absl::string_view context) {
  for (int attempt = 0;; ++attempt) {
    PGresult* result = PQexec(conn_, sql.c_str());
    const absl::Status status = StatusOf(result, conn_, context);
    PQclear(result);
    if (status.ok() || attempt > 0 || !Reconnected()) return status;
  }
}

// ---- Transaction -----------------------------------------------------------------------------

absl::StatusOr<std::unique_ptr<Transaction>> Transaction::Begin(Connection* connection, Mode mode) {
  const absl::Status begun = connection->Exec(
      mode == Mode::kWrite ? "BEGIN" : "BEGIN ISOLATION LEVEL REPEATABLE READ READ ONLY",
      "beginning a transaction");
  if (!begun.ok()) return begun;
  connection->transaction_open_ = true;
  return std::unique_ptr<Transaction>(new Transaction(connection));
}

Transaction::~Transaction() {
  if (open_) connection_->Exec("ROLLBACK").IgnoreError();
  connection_->transaction_open_ = false;
}

absl::Status Transaction::Commit() {
  if (!open_) return absl::FailedPreconditionError("transaction already finished");
  open_ = false;
  // COMMIT of a failed transaction answers ROLLBACK without an error: check the state first.
  const bool failed = connection_->in_transaction_failed();
  absl::Status committed = connection_->Exec("COMMIT", "committing");
  connection_->transaction_open_ = false;
  if (committed.ok() && failed) {
    return absl::AbortedError("the transaction had failed and was rolled back");
  }
  return committed;
}

}  // namespace hybridmap::storage::pg
