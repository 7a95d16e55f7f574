// PostgresMapStore: uploaded models and the hybrid pass's state, access tokens and the audit
// trail (the semantics of storage/sqlite/hybrid_store.cc and access_store.cc), the integrity
// check and backups.
#include <libpq-fe.h>

#include <algorithm>
#include <utility>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"
#include "absl/strings/str_split.h"
#include "storage/postgres/pg.h"
#include "storage/postgres/postgres_map_store.h"
#include "storage/postgres/postgres_map_store_impl.h"
#include "storage/status_macros.h"

namespace hybridmap::storage {
namespace {

using internal::NowNs;

constexpr absl::string_view kModelColumns =
    "model_id, class_name, mesh_format, vertices, triangles, size_x, size_y, size_z, "
    "uploaded_ns, mesh_bytes";

ModelRecord ModelFromRow(const pg::Result& rows, int i, bool with_mesh) {
  ModelRecord m;
  m.model_id = rows.Text(i, 0);
  m.class_name = rows.Text(i, 1);
  m.mesh_format = rows.Text(i, 2);
  m.vertices = static_cast<uint32_t>(rows.Int64(i, 3));
  m.triangles = static_cast<uint32_t>(rows.Int64(i, 4));
  m.size_m = {rows.Double(i, 5), rows.Double(i, 6), rows.Double(i, 7)};
  m.uploaded_ns = rows.Int64(i, 8);
  m.mesh_bytes = static_cast<uint64_t>(rows.Int64(i, 9));
  if (with_mesh) m.mesh = rows.Text(i, 10);
  return m;
}

constexpr absl::string_view kTokenColumns =
    "token_id, secret_sha256, role, robot_id, maps, created_by, created_ns, expires_ns, "
    "revoked_ns, last_used_ns";

AccessTokenRecord TokenFromRow(const pg::Result& rows, int i) {
  AccessTokenRecord t;
  t.token_id = rows.Text(i, 0);
  t.secret_sha256 = rows.Text(i, 1);
  t.role = rows.Text(i, 2);
  t.robot_id = rows.Text(i, 3);
  const std::string maps = rows.Text(i, 4);
  if (!maps.empty()) t.maps = absl::StrSplit(maps, ',');
  t.created_by = rows.Text(i, 5);
  t.created_ns = rows.Int64(i, 6);
  t.expires_ns = rows.Int64(i, 7);
  t.revoked_ns = rows.Int64(i, 8);
  t.last_used_ns = rows.Int64(i, 9);
  return t;
}

}  // namespace

// ---- Models ----------------------------------------------------------------------------------

absl::Status PostgresMapStore::PutModel(const std::string& map_name, const ModelRecord& model,
                                        bool replace) {
  STORAGE_RETURN_IF_ERROR(internal::ValidateModel(model));
  return InWrite([&]() -> absl::Status {
    STORAGE_ASSIGN_OR_RETURN(const MapRecord map, GetMapLocked(map_name));
    pg::Params params;
    params.Int64(map.id).Text(model.model_id).Text(model.class_name).Text(model.mesh_format);
    params.Int64(model.vertices).Int64(model.triangles);
    params.Double(model.size_m.x()).Double(model.size_m.y()).Double(model.size_m.z());
    params.Int64(model.uploaded_ns != 0 ? model.uploaded_ns : NowNs());
    params.Int64(static_cast<int64_t>(model.mesh.size())).Bytes(model.mesh);
    const std::string insert =
        "INSERT INTO map_models(map_id, model_id, class_name, mesh_format, vertices, triangles, "
        "size_x, size_y, size_z, uploaded_ns, mesh_bytes, mesh) "
        "VALUES ($1,$2,$3,$4,$5,$6,$7,$8,$9,$10,$11,$12)";
    const absl::Status status =
        db_->Run(replace ? insert +
                               " ON CONFLICT (map_id, model_id) DO UPDATE SET "
                               "class_name = excluded.class_name, mesh_format = "
                               "excluded.mesh_format, vertices = excluded.vertices, triangles = "
                               "excluded.triangles, size_x = excluded.size_x, size_y = "
                               "excluded.size_y, size_z = excluded.size_z, uploaded_ns = "
                               "excluded.uploaded_ns, mesh_bytes = excluded.mesh_bytes, mesh = "
                               "excluded.mesh"
                         : insert,
                 params)
            .status();
    if (absl::IsAlreadyExists(status)) return internal::ModelExists(map_name, model.model_id);
    return status;
  });
}

absl::StatusOr<std::vector<ModelRecord>> PostgresMapStore::ListModels(const std::string& map_name,
                                                                      bool with_mesh) {
  return InSnapshot([&]() -> absl::StatusOr<std::vector<ModelRecord>> {
    STORAGE_ASSIGN_OR_RETURN(const MapRecord map, GetMapLocked(map_name));
    STORAGE_ASSIGN_OR_RETURN(
        const pg::Result rows,
        db_->Run(absl::StrCat("SELECT ", kModelColumns, with_mesh ? ", mesh" : "",
                              " FROM map_models WHERE map_id = $1 ORDER BY model_id COLLATE \"C\""),
                 pg::Params().Int64(map.id)));
    std::vector<ModelRecord> out;
    for (int i = 0; i < rows.rows(); ++i) out.push_back(ModelFromRow(rows, i, with_mesh));
    return out;
  });
}

absl::StatusOr<ModelRecord> PostgresMapStore::GetModel(const std::string& map_name,
                                                       const std::string& model_id) {
  return InSnapshot([&]() -> absl::StatusOr<ModelRecord> {
    STORAGE_ASSIGN_OR_RETURN(const MapRecord map, GetMapLocked(map_name));
    STORAGE_ASSIGN_OR_RETURN(
        const pg::Result rows,
        db_->Run(absl::StrCat("SELECT ", kModelColumns,
                              ", mesh FROM map_models WHERE map_id = $1 AND model_id = $2"),
                 pg::Params().Int64(map.id).Text(model_id)));
    if (rows.rows() == 0) return internal::ModelNotFound(map_name, model_id);
    return ModelFromRow(rows, 0, true);
  });
}

// ---- The hybrid pass -------------------------------------------------------------------------

absl::StatusOr<HybridState> PostgresMapStore::HybridStateLocked(int64_t map_id) {
  HybridState state;
  STORAGE_ASSIGN_OR_RETURN(const VersionBounds bounds, VersionBoundsLocked(map_id));
  state.latest_version = bounds.latest;
  STORAGE_ASSIGN_OR_RETURN(
      const pg::Result rows,
      db_->Run("SELECT source_version, pass_version, complete_version, passes, updated_ns, "
               "rebuild_requested_ns FROM hybrid_state WHERE map_id = $1",
               pg::Params().Int64(map_id)));
  if (rows.rows() == 1) {
    state.source_version = rows.Int64(0, 0);
    state.pass_version = rows.Int64(0, 1);
    state.hybrid_version = rows.Int64(0, 2);
    state.passes = static_cast<uint64_t>(rows.Int64(0, 3));
    state.updated_ns = rows.Int64(0, 4);
    state.rebuild_requested_ns = rows.Int64(0, 5);
  }
  return state;
}

absl::StatusOr<HybridState> PostgresMapStore::GetHybridState(const std::string& map_name) {
  return InSnapshot([&]() -> absl::StatusOr<HybridState> {
    STORAGE_ASSIGN_OR_RETURN(const MapRecord map, GetMapLocked(map_name));
    return HybridStateLocked(map.id);
  });
}

absl::Status PostgresMapStore::RecordHybridPassLocked(int64_t map_id, core::Version source_version,
                                                      core::Version pass_version,
                                                      int64_t rebuild_ns, int64_t now_ns) {
  STORAGE_ASSIGN_OR_RETURN(const HybridState before, HybridStateLocked(map_id));
  STORAGE_ASSIGN_OR_RETURN(const core::Version complete,
                           internal::HybridPassComplete(before, source_version, pass_version));
  STORAGE_RETURN_IF_ERROR(
      db_->Run("INSERT INTO hybrid_state(map_id, source_version, pass_version, complete_version, "
               "passes, updated_ns) VALUES ($1, $2, $3, $4, 1, $5) ON CONFLICT (map_id) DO UPDATE "
               "SET source_version = $2, pass_version = $3, complete_version = $4, "
               "passes = hybrid_state.passes + 1, updated_ns = $5",
               pg::Params()
                   .Int64(map_id)
                   .Int64(source_version)
                   .Int64(pass_version)
                   .Int64(complete)
                   .Int64(now_ns))
          .status());
  return ClearRebuildLocked(map_id, rebuild_ns);
}

// The request a full pass answered is cleared only if it is still the recorded one.
absl::Status PostgresMapStore::ClearRebuildLocked(int64_t map_id, int64_t rebuild_ns) {
  if (rebuild_ns <= 0) return absl::OkStatus();
  return db_
      ->Run(
          "UPDATE hybrid_state SET rebuild_requested_ns = 0 WHERE map_id = $1 AND "
          "rebuild_requested_ns = $2",
          pg::Params().Int64(map_id).Int64(rebuild_ns))
      .status();
}

absl::StatusOr<core::Version> PostgresMapStore::RequestHybridRebuild(const std::string& map_name) {
  return InWrite([&]() -> absl::StatusOr<core::Version> {
    STORAGE_ASSIGN_OR_RETURN(const MapRecord map, GetMapLocked(map_name, /*lock=*/true));
    STORAGE_ASSIGN_OR_RETURN(const HybridState before, HybridStateLocked(map.id));
    STORAGE_ASSIGN_OR_RETURN(const int64_t requested,
                             internal::NextRebuildRequestNs(map_name, before));
    STORAGE_RETURN_IF_ERROR(
        db_->Run("INSERT INTO hybrid_state(map_id, source_version, pass_version, "
                 "complete_version, passes, updated_ns, rebuild_requested_ns) "
                 "VALUES ($1, 0, 0, 0, 0, $2, $2) ON CONFLICT (map_id) DO UPDATE SET "
                 "rebuild_requested_ns = $2, updated_ns = $2",
                 pg::Params().Int64(map.id).Int64(requested))
            .status());
    return before.latest_version;
  });
}

absl::Status PostgresMapStore::RecordHybridCovered(const std::string& map_name,
                                                   core::Version source_version,
                                                   int64_t rebuild_ns) {
  return InWrite([&]() -> absl::Status {
    STORAGE_ASSIGN_OR_RETURN(const MapRecord map, GetMapLocked(map_name, /*lock=*/true));
    STORAGE_ASSIGN_OR_RETURN(const HybridState before, HybridStateLocked(map.id));
    STORAGE_RETURN_IF_ERROR(internal::CheckHybridCovered(map_name, before, source_version));
    STORAGE_RETURN_IF_ERROR(
        db_->Run("INSERT INTO hybrid_state(map_id, source_version, pass_version, "
                 "complete_version, passes, updated_ns) VALUES ($1, $2, 0, $2, 0, $3) "
                 "ON CONFLICT (map_id) DO UPDATE SET source_version = $2, complete_version = $2, "
                 "updated_ns = $3",
                 pg::Params().Int64(map.id).Int64(source_version).Int64(NowNs()))
            .status());
    return ClearRebuildLocked(map.id, rebuild_ns);
  });
}

// ---- Access tokens and the audit trail -------------------------------------------------------

absl::Status PostgresMapStore::CreateAccessToken(const AccessTokenRecord& token) {
  STORAGE_RETURN_IF_ERROR(internal::ValidateToken(token));
  return InWrite([&]() -> absl::Status {
    pg::Params params;
    params.Text(token.token_id).Bytes(token.secret_sha256).Text(token.role).Text(token.robot_id);
    params.Text(absl::StrJoin(token.maps, ",")).Text(token.created_by);
    params.Int64(token.created_ns != 0 ? token.created_ns : NowNs()).Int64(token.expires_ns);
    params.Int64(token.revoked_ns).Int64(token.last_used_ns);
    const absl::Status status = db_->Run(absl::StrCat("INSERT INTO access_tokens(", kTokenColumns,
                                                      ") VALUES ($1,$2,$3,$4,$5,$6,$7,$8,$9,$10)"),
                                         params)
                                    .status();
    if (absl::IsAlreadyExists(status)) return internal::TokenExists(token.token_id);
    return status;
  });
}

absl::StatusOr<AccessTokenRecord> PostgresMapStore::GetAccessToken(const std::string& token_id) {
  absl::MutexLock lock(&mu_);
  STORAGE_ASSIGN_OR_RETURN(
      const pg::Result rows,
      db_->Run(absl::StrCat("SELECT ", kTokenColumns, " FROM access_tokens WHERE token_id = $1"),
               pg::Params().Text(token_id)));
  if (rows.rows() == 0) return internal::TokenNotFound(token_id);
  return TokenFromRow(rows, 0);
}

absl::StatusOr<std::vector<AccessTokenRecord>> PostgresMapStore::ListAccessTokens() {
  absl::MutexLock lock(&mu_);
  STORAGE_ASSIGN_OR_RETURN(
      const pg::Result rows,
      db_->Run(absl::StrCat("SELECT ", kTokenColumns,
                            " FROM access_tokens ORDER BY created_ns, token_id COLLATE \"C\"")));
  std::vector<AccessTokenRecord> out;
  for (int i = 0; i < rows.rows(); ++i) out.push_back(TokenFromRow(rows, i));
  return out;
}

absl::Status PostgresMapStore::RevokeAccessToken(const std::string& token_id, int64_t revoked_ns) {
  absl::MutexLock lock(&mu_);
  STORAGE_ASSIGN_OR_RETURN(
      const pg::Result updated,
      db_->Run("UPDATE access_tokens SET revoked_ns = CASE WHEN revoked_ns = 0 THEN $1 ELSE "
               "revoked_ns END WHERE token_id = $2",
               pg::Params().Int64(std::max<int64_t>(revoked_ns, 1)).Text(token_id)));
  if (updated.Affected() == 0) return internal::TokenNotFound(token_id);
  return absl::OkStatus();
}

absl::Status PostgresMapStore::TouchAccessToken(const std::string& token_id, int64_t used_ns) {
  absl::MutexLock lock(&mu_);
  STORAGE_ASSIGN_OR_RETURN(
      const pg::Result updated,
      db_->Run("UPDATE access_tokens SET last_used_ns = GREATEST(last_used_ns, $1) "
               "WHERE token_id = $2",
               pg::Params().Int64(used_ns).Text(token_id)));
  if (updated.Affected() == 0) return internal::TokenNotFound(token_id);
  return absl::OkStatus();
}

absl::StatusOr<int64_t> PostgresMapStore::AppendAudit(const AuditRecord& r, size_t keep_rows) {
  if (keep_rows == 0) return absl::InvalidArgumentError("the audit trail must keep >= 1 row");
  return InWrite([&]() -> absl::StatusOr<int64_t> {
    STORAGE_ASSIGN_OR_RETURN(
        const pg::Result inserted,
        db_->Run("INSERT INTO audit_log(at_ns, principal, method, target, peer, code, message) "
                 "VALUES ($1,$2,$3,$4,$5,$6,$7) RETURNING id",
                 pg::Params()
                     .Int64(r.at_ns != 0 ? r.at_ns : NowNs())
                     .Text(r.principal)
                     .Text(r.method)
                     .Text(r.target)
                     .Text(r.peer)
                     .Int64(r.code)
                     .Text(r.message)));
    const int64_t id = inserted.Int64(0, 0);
    STORAGE_RETURN_IF_ERROR(db_->Run("DELETE FROM audit_log WHERE id <= $1",
                                     pg::Params().Int64(id - static_cast<int64_t>(keep_rows)))
                                .status());
    return id;
  });
}

absl::Status PostgresMapStore::SetAuditOutcome(int64_t id, const std::string& target, int code,
                                               const std::string& message) {
  absl::MutexLock lock(&mu_);
  STORAGE_ASSIGN_OR_RETURN(
      const pg::Result updated,
      db_->Run("UPDATE audit_log SET target = $1, code = $2, message = $3 WHERE id = $4",
               pg::Params().Text(target).Int64(code).Text(message).Int64(id)));
  if (updated.Affected() == 0) {
    return absl::NotFoundError(absl::StrCat("audit row ", id, " is not kept"));
  }
  return absl::OkStatus();
}

absl::StatusOr<std::vector<AuditRecord>> PostgresMapStore::ListAudit(int64_t since_ns,
                                                                     size_t max_rows) {
  absl::MutexLock lock(&mu_);
  // The newest max_rows at or after since_ns, then oldest first.
  STORAGE_ASSIGN_OR_RETURN(
      const pg::Result rows,
      db_->Run("SELECT * FROM (SELECT id, at_ns, principal, method, target, peer, code, message "
               "FROM audit_log WHERE at_ns >= $1 ORDER BY id DESC LIMIT $2) newest ORDER BY id",
               pg::Params().Int64(since_ns).Int64(
                   static_cast<int64_t>(std::min<size_t>(max_rows, INT64_MAX)))));
  std::vector<AuditRecord> out;
  for (int i = 0; i < rows.rows(); ++i) {
    AuditRecord record;
    record.id = rows.Int64(i, 0);
    record.at_ns = rows.Int64(i, 1);
    record.principal = rows.Text(i, 2);
    record.method = rows.Text(i, 3);
    record.target = rows.Text(i, 4);
    record.peer = rows.Text(i, 5);
    record.code = static_cast<int>(rows.Int64(i, 6));
    record.message = rows.Text(i, 7);
    out.push_back(std::move(record));
  }
  return out;
}

// ---- Integrity, backups, the backend ---------------------------------------------------------

absl::StatusOr<std::string> PostgresMapStore::IntegrityCheck() {
  return InSnapshot([&]() -> absl::StatusOr<std::string> {
    std::vector<std::string> problems;
    STORAGE_ASSIGN_OR_RETURN(const pg::Result version,
                             db_->Run("SELECT value FROM meta WHERE key = 'schema_version'"));
    if (version.rows() != 1 || version.Text(0, 0) != std::to_string(kPostgresSchemaVersion)) {
      problems.push_back(absl::StrCat("schema version is not ", kPostgresSchemaVersion));
    }
    STORAGE_ASSIGN_OR_RETURN(
        const pg::Result tables,
        db_->Run("SELECT t FROM unnest(ARRAY['maps', 'robots', 'sessions', 'scans', "
                 "'map_versions', 'tiles', 'scan_registrations', 'map_models', 'hybrid_state', "
                 "'access_tokens', 'audit_log']) t WHERE to_regclass(t) IS NULL"));
    for (int i = 0; i < tables.rows(); ++i) {
      problems.push_back(absl::StrCat("table ", tables.Text(i, 0), " is missing"));
    }
    if (!problems.empty()) return absl::StrJoin(problems, "\n");
    // Row invariants the schema cannot state: each query counts the rows that break one.
    const std::pair<const char*, const char*> kInvariants[] = {
        {"SELECT COUNT(*) FROM (SELECT 1 FROM tiles GROUP BY map_id, layer, lod, ix, iy, iz, "
         "valid_from HAVING MIN(part) <> 0 OR MAX(part) <> COUNT(*) - 1 OR "
         "COUNT(DISTINCT content_hash) <> 1) bad",
         "tile(s) with missing parts or more than one content hash"},
        {"SELECT COUNT(*) FROM tiles t JOIN maps m ON m.id = t.map_id WHERE t.valid_from > "
         "COALESCE((SELECT MAX(version) FROM map_versions v WHERE v.map_id = m.id), "
         "m.oldest_version)",
         "tile row(s) written by a version the map does not have"},
    };
    for (const auto& [sql, what] : kInvariants) {
      STORAGE_ASSIGN_OR_RETURN(const pg::Result bad, db_->Run(sql));
      if (bad.Int64(0, 0) > 0) problems.push_back(absl::StrCat(bad.Int64(0, 0), " ", what));
    }
    return problems.empty() ? std::string("ok") : absl::StrJoin(problems, "\n");
  });
}

absl::Status PostgresMapStore::BackupTo(const std::string& path) {
  return absl::UnimplementedError(absl::StrCat(
      "a PostgreSQL map store is not backed up into a file (", path,
      "): use PostgreSQL's tools, pg_dump for a consistent copy or pg_basebackup with WAL "
      "archiving (docs/storage.md, \"PostgreSQL\")"));
}

std::string PostgresBackend::Describe() const {
  char* error = nullptr;
  PQconninfoOption* options = PQconninfoParse(conninfo_.c_str(), &error);
  if (options == nullptr) {
    PQfreemem(error);
    return "postgres:(unparsable connection string)";
  }
  std::vector<std::string> parts;
  for (const PQconninfoOption* o = options; o->keyword != nullptr; ++o) {
    if (o->val == nullptr || *o->val == '\0' || std::string(o->keyword) == "password") continue;
    parts.push_back(absl::StrCat(o->keyword, "=", o->val));
  }
  PQconninfoFree(options);
  return absl::StrCat("postgres:", absl::StrJoin(parts, " "));
}

}  // namespace hybridmap::storage
