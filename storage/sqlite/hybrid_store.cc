// Schema v3: the models operators upload into a map's library, and the hybrid pass's state.
#include <algorithm>
#include <cmath>

#include "absl/strings/str_cat.h"
#include "storage/sqlite/sqlite.h"
#include "storage/sqlite/sqlite_map_store.h"
#include "storage/sqlite/sqlite_map_store_impl.h"
#include "storage/status_macros.h"

namespace hybridmap::storage {
namespace {

using internal::NowNs;

using internal::ValidateModel;

constexpr char kModelColumns[] =
    "model_id, class_name, mesh_format, vertices, triangles, size_x, size_y, size_z, "
    "uploaded_ns, mesh_bytes";

ModelRecord ModelFromRow(const Statement& row, bool with_mesh) {
  ModelRecord m;
  m.model_id = row.ColumnText(0);
  m.class_name = row.ColumnText(1);
  m.mesh_format = row.ColumnText(2);
  m.vertices = static_cast<uint32_t>(row.ColumnInt64(3));
  m.triangles = static_cast<uint32_t>(row.ColumnInt64(4));
  m.size_m = {row.ColumnDouble(5), row.ColumnDouble(6), row.ColumnDouble(7)};
  m.uploaded_ns = row.ColumnInt64(8);
  m.mesh_bytes = static_cast<uint64_t>(row.ColumnInt64(9));
  if (with_mesh) m.mesh = row.ColumnBlob(10);
  return m;
}

}  // namespace

absl::Status SqliteMapStore::Impl::PutModel(const std::string& map_name, const ModelRecord& model,
                                            bool replace) {
  STORAGE_RETURN_IF_ERROR(ValidateModel(model));
  absl::MutexLock lock(&mu_);
  STORAGE_ASSIGN_OR_RETURN(Transaction txn,
                           Transaction::Begin(db_.get(), Transaction::Mode::kImmediate));
  STORAGE_ASSIGN_OR_RETURN(const MapRecord map, GetMapLocked(map_name));
  STORAGE_ASSIGN_OR_RETURN(
      Statement * insert,
      db_->Cached(replace ? "INSERT OR REPLACE INTO map_models(map_id, model_id, class_name, "
                            "mesh_format, vertices, triangles, size_x, size_y, size_z, "
                            "uploaded_ns, mesh_bytes, mesh) VALUES (?,?,?,?,?,?,?,?,?,?,?,?)"
                          : "INSERT INTO map_models(map_id, model_id, class_name, mesh_format, "
                            "vertices, triangles, size_x, size_y, size_z, uploaded_ns, "
                            "mesh_bytes, mesh) VALUES (?,?,?,?,?,?,?,?,?,?,?,?)"));
  ScopedReset reset(insert);
  STORAGE_RETURN_IF_ERROR(insert->BindAll(
      map.id, model.model_id, model.class_name, model.mesh_format, model.vertices, model.triangles,
      model.size_m.x(), model.size_m.y(), model.size_m.z(),
      model.uploaded_ns != 0 ? model.uploaded_ns : NowNs(), model.mesh.size(), Blob{model.mesh}));
  const absl::Status status = insert->Run();
  if (absl::IsAlreadyExists(status)) return internal::ModelExists(map_name, model.model_id);
  STORAGE_RETURN_IF_ERROR(status);
  return txn.Commit();
}

absl::StatusOr<std::vector<ModelRecord>> SqliteMapStore::Impl::ListModels(
    const std::string& map_name, bool with_mesh) {
  absl::MutexLock lock(&mu_);
  STORAGE_ASSIGN_OR_RETURN(Transaction txn,
                           Transaction::Begin(db_.get(), Transaction::Mode::kDeferred));
  STORAGE_ASSIGN_OR_RETURN(const MapRecord map, GetMapLocked(map_name));
  STORAGE_ASSIGN_OR_RETURN(
      Statement * list,
      db_->Cached(absl::StrCat("SELECT ", kModelColumns, with_mesh ? ", mesh" : "",
                               " FROM map_models WHERE map_id = ? ORDER BY model_id")));
  ScopedReset reset(list);
  STORAGE_RETURN_IF_ERROR(list->BindAll(map.id));
  std::vector<ModelRecord> out;
  while (true) {
    STORAGE_ASSIGN_OR_RETURN(const bool row, list->Step());
    if (!row) break;
    out.push_back(ModelFromRow(*list, with_mesh));
  }
  return out;
}

absl::StatusOr<ModelRecord> SqliteMapStore::Impl::GetModel(const std::string& map_name,
                                                           const std::string& model_id) {
  absl::MutexLock lock(&mu_);
  STORAGE_ASSIGN_OR_RETURN(Transaction txn,
                           Transaction::Begin(db_.get(), Transaction::Mode::kDeferred));
  STORAGE_ASSIGN_OR_RETURN(const MapRecord map, GetMapLocked(map_name));
  STORAGE_ASSIGN_OR_RETURN(
      Statement * get,
      db_->Cached(absl::StrCat("SELECT ", kModelColumns,
                               ", mesh FROM map_models WHERE map_id = ? AND model_id = ?")));
  ScopedReset reset(get);
  STORAGE_RETURN_IF_ERROR(get->BindAll(map.id, model_id));
  STORAGE_ASSIGN_OR_RETURN(const bool row, get->Step());
  if (!row) return internal::ModelNotFound(map_name, model_id);
  return ModelFromRow(*get, true);
}

absl::StatusOr<HybridState> SqliteMapStore::Impl::HybridStateLocked(int64_t map_id) {
  HybridState state;
  STORAGE_ASSIGN_OR_RETURN(const VersionBounds bounds, VersionBoundsLocked(map_id));
  state.latest_version = bounds.latest;
  STORAGE_ASSIGN_OR_RETURN(
      Statement * get,
      db_->Cached("SELECT source_version, pass_version, complete_version, passes, updated_ns, "
                  "rebuild_requested_ns FROM hybrid_state WHERE map_id = ?"));
  ScopedReset reset(get);
  STORAGE_RETURN_IF_ERROR(get->BindAll(map_id));
  STORAGE_ASSIGN_OR_RETURN(const bool row, get->Step());
  if (row) {
    state.source_version = get->ColumnInt64(0);
    state.pass_version = get->ColumnInt64(1);
    state.hybrid_version = get->ColumnInt64(2);
    state.passes = static_cast<uint64_t>(get->ColumnInt64(3));
    state.updated_ns = get->ColumnInt64(4);
    state.rebuild_requested_ns = get->ColumnInt64(5);
  }
  return state;
}

absl::StatusOr<HybridState> SqliteMapStore::Impl::GetHybridState(const std::string& map_name) {
  absl::MutexLock lock(&mu_);
  STORAGE_ASSIGN_OR_RETURN(Transaction txn,
                           Transaction::Begin(db_.get(), Transaction::Mode::kDeferred));
  STORAGE_ASSIGN_OR_RETURN(const MapRecord map, GetMapLocked(map_name));
  return HybridStateLocked(map.id);
}

absl::Status SqliteMapStore::Impl::RecordHybridPassLocked(int64_t map_id,
                                                          core::Version source_version,
                                                          core::Version pass_version,
                                                          int64_t rebuild_ns, int64_t now_ns) {
  STORAGE_ASSIGN_OR_RETURN(const HybridState before, HybridStateLocked(map_id));
  STORAGE_ASSIGN_OR_RETURN(const core::Version complete,
                           internal::HybridPassComplete(before, source_version, pass_version));
  STORAGE_ASSIGN_OR_RETURN(
      Statement * upsert,
      db_->Cached("INSERT INTO hybrid_state(map_id, source_version, pass_version, "
                  "complete_version, passes, updated_ns) VALUES (?1, ?2, ?3, ?4, 1, ?5) "
                  "ON CONFLICT(map_id) DO UPDATE SET source_version = ?2, pass_version = ?3, "
                  "complete_version = ?4, passes = passes + 1, updated_ns = ?5"));
  ScopedReset reset(upsert);
  STORAGE_RETURN_IF_ERROR(upsert->BindAll(map_id, source_version, pass_version, complete, now_ns));
  STORAGE_RETURN_IF_ERROR(upsert->Run());
  return ClearRebuildLocked(map_id, rebuild_ns);
}

// The request a full pass answered is cleared only if it is still the recorded one: a request
// made while the pass ran asks for a pass over newer points.
absl::Status SqliteMapStore::Impl::ClearRebuildLocked(int64_t map_id, int64_t rebuild_ns) {
  if (rebuild_ns <= 0) return absl::OkStatus();
  STORAGE_ASSIGN_OR_RETURN(Statement * clear,
                           db_->Cached("UPDATE hybrid_state SET rebuild_requested_ns = 0 "
                                       "WHERE map_id = ?1 AND rebuild_requested_ns = ?2"));
  ScopedReset reset(clear);
  STORAGE_RETURN_IF_ERROR(clear->BindAll(map_id, rebuild_ns));
  return clear->Run();
}

absl::StatusOr<core::Version> SqliteMapStore::Impl::RequestHybridRebuild(
    const std::string& map_name) {
  absl::MutexLock lock(&mu_);
  STORAGE_ASSIGN_OR_RETURN(Transaction txn,
                           Transaction::Begin(db_.get(), Transaction::Mode::kImmediate));
  STORAGE_ASSIGN_OR_RETURN(const MapRecord map, GetMapLocked(map_name));
  STORAGE_ASSIGN_OR_RETURN(const HybridState before, HybridStateLocked(map.id));
  STORAGE_ASSIGN_OR_RETURN(const int64_t requested,
                           internal::NextRebuildRequestNs(map_name, before));
  STORAGE_ASSIGN_OR_RETURN(
      Statement * upsert,
      db_->Cached("INSERT INTO hybrid_state(map_id, source_version, pass_version, "
                  "complete_version, passes, updated_ns, rebuild_requested_ns) "
                  "VALUES (?1, 0, 0, 0, 0, ?2, ?2) "
                  "ON CONFLICT(map_id) DO UPDATE SET rebuild_requested_ns = ?2, updated_ns = ?2"));
  ScopedReset reset(upsert);
  STORAGE_RETURN_IF_ERROR(upsert->BindAll(map.id, requested));
  STORAGE_RETURN_IF_ERROR(upsert->Run());
  STORAGE_RETURN_IF_ERROR(txn.Commit());
  return before.latest_version;
}

absl::Status SqliteMapStore::Impl::RecordHybridCovered(const std::string& map_name,
                                                       core::Version source_version,
                                                       int64_t rebuild_ns) {
  absl::MutexLock lock(&mu_);
  STORAGE_ASSIGN_OR_RETURN(Transaction txn,
                           Transaction::Begin(db_.get(), Transaction::Mode::kImmediate));
  STORAGE_ASSIGN_OR_RETURN(const MapRecord map, GetMapLocked(map_name));
  STORAGE_ASSIGN_OR_RETURN(const HybridState before, HybridStateLocked(map.id));
  STORAGE_RETURN_IF_ERROR(internal::CheckHybridCovered(map_name, before, source_version));
  STORAGE_ASSIGN_OR_RETURN(
      Statement * upsert,
      db_->Cached("INSERT INTO hybrid_state(map_id, source_version, pass_version, "
                  "complete_version, passes, updated_ns) VALUES (?1, ?2, 0, ?2, 0, ?3) "
                  "ON CONFLICT(map_id) DO UPDATE SET source_version = ?2, complete_version = ?2, "
                  "updated_ns = ?3"));
  ScopedReset reset(upsert);
  STORAGE_RETURN_IF_ERROR(upsert->BindAll(map.id, source_version, NowNs()));
  STORAGE_RETURN_IF_ERROR(upsert->Run());
  STORAGE_RETURN_IF_ERROR(ClearRebuildLocked(map.id, rebuild_ns));
  return txn.Commit();
}

// ---- MapStore forwarding ---------------------------------------------------------------------

absl::Status SqliteMapStore::PutModel(const std::string& map_name, const ModelRecord& model,
                                      bool replace) {
  return impl_->PutModel(map_name, model, replace);
}
absl::StatusOr<std::vector<ModelRecord>> SqliteMapStore::ListModels(const std::string& map_name,
                                                                    bool with_mesh) {
  return impl_->ListModels(map_name, with_mesh);
}
absl::StatusOr<ModelRecord> SqliteMapStore::GetModel(const std::string& map_name,
                                                     const std::string& model_id) {
  return impl_->GetModel(map_name, model_id);
}
absl::StatusOr<HybridState> SqliteMapStore::GetHybridState(const std::string& map_name) {
  return impl_->GetHybridState(map_name);
}
absl::Status SqliteMapStore::RecordHybridCovered(const std::string& map_name,
                                                 core::Version source_version, int64_t rebuild_ns) {
  return impl_->RecordHybridCovered(map_name, source_version, rebuild_ns);
}
absl::StatusOr<core::Version> SqliteMapStore::RequestHybridRebuild(const std::string& map_name) {
  return impl_->RequestHybridRebuild(map_name);
}

}  // namespace hybridmap::storage
