// Schema v5: access tokens and the audit trail. The rules (who may do what) live in service/;
// here only the rows.
#include <algorithm>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"
#include "absl/strings/str_split.h"
#include "storage/sqlite/sqlite.h"
#include "storage/sqlite/sqlite_map_store.h"
#include "storage/sqlite/sqlite_map_store_impl.h"
#include "storage/status_macros.h"

namespace hybridmap::storage {
namespace {

using internal::NowNs;

using internal::TokenNotFound;
using internal::ValidateToken;

constexpr char kTokenColumns[] =
    "token_id, secret_sha256, role, robot_id, maps, created_by, created_ns, expires_ns, "
    "revoked_ns, last_used_ns";

AccessTokenRecord TokenFromRow(const Statement& row) {
  AccessTokenRecord t;
  t.token_id = row.ColumnText(0);
  t.secret_sha256 = row.ColumnBlob(1);
  t.role = row.ColumnText(2);
  t.robot_id = row.ColumnText(3);
  const std::string maps = row.ColumnText(4);
  if (!maps.empty()) t.maps = absl::StrSplit(maps, ',');
  t.created_by = row.ColumnText(5);
  t.created_ns = row.ColumnInt64(6);
  t.expires_ns = row.ColumnInt64(7);
  t.revoked_ns = row.ColumnInt64(8);
  t.last_used_ns = row.ColumnInt64(9);
  return t;
}

}  // namespace

absl::Status SqliteMapStore::Impl::CreateAccessToken(const AccessTokenRecord& token) {
  STORAGE_RETURN_IF_ERROR(ValidateToken(token));
  absl::MutexLock lock(&mu_);
  STORAGE_ASSIGN_OR_RETURN(Statement * insert,
                           db_->Cached(absl::StrCat("INSERT INTO access_tokens(", kTokenColumns,
                                                    ") VALUES (?,?,?,?,?,?,?,?,?,?)")));
  ScopedReset reset(insert);
  STORAGE_RETURN_IF_ERROR(insert->BindAll(token.token_id, Blob{token.secret_sha256}, token.role,
                                          token.robot_id, absl::StrJoin(token.maps, ","),
                                          token.created_by,
                                          token.created_ns != 0 ? token.created_ns : NowNs(),
                                          token.expires_ns, token.revoked_ns, token.last_used_ns));
  // token_id is the primary key: a clash comes back ALREADY_EXISTS (StatusCodeFromSqlite).
  const absl::Status status = insert->Run();
  if (absl::IsAlreadyExists(status)) return internal::TokenExists(token.token_id);
  return status;
}

absl::StatusOr<AccessTokenRecord> SqliteMapStore::Impl::GetAccessToken(
    const std::string& token_id) {
  absl::MutexLock lock(&mu_);
  STORAGE_ASSIGN_OR_RETURN(Statement * get,
                           db_->Cached(absl::StrCat("SELECT ", kTokenColumns,
                                                    " FROM access_tokens WHERE token_id = ?")));
  ScopedReset reset(get);
  STORAGE_RETURN_IF_ERROR(get->BindAll(token_id));
  STORAGE_ASSIGN_OR_RETURN(const bool row, get->Step());
  if (!row) return TokenNotFound(token_id);
  return TokenFromRow(*get);
}

absl::StatusOr<std::vector<AccessTokenRecord>> SqliteMapStore::Impl::ListAccessTokens() {
  absl::MutexLock lock(&mu_);
  STORAGE_ASSIGN_OR_RETURN(
      Statement * list,
      db_->Cached(absl::StrCat("SELECT ", kTokenColumns,
                               " FROM access_tokens ORDER BY created_ns, token_id")));
  ScopedReset reset(list);
  std::vector<AccessTokenRecord> out;
  while (true) {
    STORAGE_ASSIGN_OR_RETURN(const bool row, list->Step());
    if (!row) break;
    out.push_back(TokenFromRow(*list));
  }
  return out;
}

absl::Status SqliteMapStore::Impl::RevokeAccessToken(const std::string& token_id,
                                                     int64_t revoked_ns) {
  absl::MutexLock lock(&mu_);
  STORAGE_ASSIGN_OR_RETURN(
      Statement * update,
      db_->Cached("UPDATE access_tokens SET revoked_ns = CASE WHEN revoked_ns = 0 THEN ?1 ELSE "
                  "revoked_ns END WHERE token_id = ?2"));
  ScopedReset reset(update);
  STORAGE_RETURN_IF_ERROR(update->BindAll(std::max<int64_t>(revoked_ns, 1), token_id));
  STORAGE_RETURN_IF_ERROR(update->Run());
  if (db_->Changes() == 0) return TokenNotFound(token_id);
  return absl::OkStatus();
}

absl::Status SqliteMapStore::Impl::TouchAccessToken(const std::string& token_id, int64_t used_ns) {
  absl::MutexLock lock(&mu_);
  STORAGE_ASSIGN_OR_RETURN(
      Statement * update,
      db_->Cached("UPDATE access_tokens SET last_used_ns = max(last_used_ns, ?1) "
                  "WHERE token_id = ?2"));
  ScopedReset reset(update);
  STORAGE_RETURN_IF_ERROR(update->BindAll(used_ns, token_id));
  STORAGE_RETURN_IF_ERROR(update->Run());
  if (db_->Changes() == 0) return TokenNotFound(token_id);
  return absl::OkStatus();
}

absl::StatusOr<int64_t> SqliteMapStore::Impl::AppendAudit(const AuditRecord& r, size_t keep_rows) {
  if (keep_rows == 0) return absl::InvalidArgumentError("the audit trail must keep >= 1 row");
  absl::MutexLock lock(&mu_);
  STORAGE_ASSIGN_OR_RETURN(Transaction txn,
                           Transaction::Begin(db_.get(), Transaction::Mode::kImmediate));
  STORAGE_ASSIGN_OR_RETURN(
      Statement * insert,
      db_->Cached("INSERT INTO audit_log(at_ns, principal, method, target, peer, code, message) "
                  "VALUES (?,?,?,?,?,?,?)"));
  {
    ScopedReset reset(insert);
    STORAGE_RETURN_IF_ERROR(insert->BindAll(r.at_ns != 0 ? r.at_ns : NowNs(), r.principal, r.method,
                                            r.target, r.peer, r.code, r.message));
    STORAGE_RETURN_IF_ERROR(insert->Run());
  }
  const int64_t id = db_->LastInsertRowId();
  STORAGE_ASSIGN_OR_RETURN(Statement * trim, db_->Cached("DELETE FROM audit_log WHERE id <= ?"));
  ScopedReset reset(trim);
  STORAGE_RETURN_IF_ERROR(trim->BindAll(id - static_cast<int64_t>(keep_rows)));
  STORAGE_RETURN_IF_ERROR(trim->Run());
  STORAGE_RETURN_IF_ERROR(txn.Commit());
  return id;
}

absl::Status SqliteMapStore::Impl::SetAuditOutcome(int64_t id, const std::string& target, int code,
                                                   const std::string& message) {
  absl::MutexLock lock(&mu_);
  STORAGE_ASSIGN_OR_RETURN(
      Statement * update,
      db_->Cached("UPDATE audit_log SET target = ?1, code = ?2, message = ?3 WHERE id = ?4"));
  ScopedReset reset(update);
  STORAGE_RETURN_IF_ERROR(update->BindAll(target, code, message, id));
  STORAGE_RETURN_IF_ERROR(update->Run());
  if (db_->Changes() == 0)
    return absl::NotFoundError(absl::StrCat("audit row ", id, " is not kept"));
  return absl::OkStatus();
}

absl::StatusOr<std::vector<AuditRecord>> SqliteMapStore::Impl::ListAudit(int64_t since_ns,
                                                                         size_t max_rows) {
  absl::MutexLock lock(&mu_);
  // The newest max_rows at or after since_ns, then oldest first.
  STORAGE_ASSIGN_OR_RETURN(
      Statement * list,
      db_->Cached("SELECT * FROM (SELECT id, at_ns, principal, method, target, peer, code, "
                  "message FROM audit_log WHERE at_ns >= ? ORDER BY id DESC LIMIT ?) "
                  "ORDER BY id"));
  ScopedReset reset(list);
  STORAGE_RETURN_IF_ERROR(list->BindAll(since_ns, max_rows));
  std::vector<AuditRecord> out;
  while (true) {
    STORAGE_ASSIGN_OR_RETURN(const bool row, list->Step());
    if (!row) break;
    AuditRecord r;
    r.id = list->ColumnInt64(0);
    r.at_ns = list->ColumnInt64(1);
    r.principal = list->ColumnText(2);
    r.method = list->ColumnText(3);
    r.target = list->ColumnText(4);
    r.peer = list->ColumnText(5);
    r.code = static_cast<int>(list->ColumnInt64(6));
    r.message = list->ColumnText(7);
    out.push_back(std::move(r));
  }
  return out;
}

// ---- MapStore forwarding ---------------------------------------------------------------------

absl::Status SqliteMapStore::CreateAccessToken(const AccessTokenRecord& token) {
  return impl_->CreateAccessToken(token);
}
absl::StatusOr<AccessTokenRecord> SqliteMapStore::GetAccessToken(const std::string& token_id) {
  return impl_->GetAccessToken(token_id);
}
absl::StatusOr<std::vector<AccessTokenRecord>> SqliteMapStore::ListAccessTokens() {
  return impl_->ListAccessTokens();
}
absl::Status SqliteMapStore::RevokeAccessToken(const std::string& token_id, int64_t revoked_ns) {
  return impl_->RevokeAccessToken(token_id, revoked_ns);
}
absl::Status SqliteMapStore::TouchAccessToken(const std::string& token_id, int64_t used_ns) {
  return impl_->TouchAccessToken(token_id, used_ns);
}
absl::StatusOr<int64_t> SqliteMapStore::AppendAudit(const AuditRecord& record, size_t keep_rows) {
  return impl_->AppendAudit(record, keep_rows);
}
absl::Status SqliteMapStore::SetAuditOutcome(int64_t id, const std::string& target, int code,
                                             const std::string& message) {
  return impl_->SetAuditOutcome(id, target, code, message);
}
absl::StatusOr<std::vector<AuditRecord>> SqliteMapStore::ListAudit(int64_t since_ns,
                                                                   size_t max_rows) {
  return impl_->ListAudit(since_ns, max_rows);
}

}  // namespace hybridmap::storage
