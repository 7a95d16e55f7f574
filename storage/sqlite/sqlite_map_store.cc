#include "storage/sqlite/sqlite_map_store.h"

#include <sqlite3.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <iterator>
#include <system_error>
#include <utility>

#include "absl/base/thread_annotations.h"
#include "absl/status/status.h"
#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"
#include "absl/synchronization/mutex.h"
#include "storage/sqlite/schema_migrations.h"
#include "storage/sqlite/sqlite.h"
#include "storage/sqlite/sqlite_map_store_impl.h"
#include "storage/status_macros.h"

namespace hybridmap::storage {
namespace internal {

core::Pose PoseFromColumns(const Statement& row, int first) {
  core::Pose pose;
  pose.translation = Eigen::Vector3d(row.ColumnDouble(first), row.ColumnDouble(first + 1),
                                     row.ColumnDouble(first + 2));
  pose.rotation = Eigen::Quaterniond(row.ColumnDouble(first + 6), row.ColumnDouble(first + 3),
                                     row.ColumnDouble(first + 4), row.ColumnDouble(first + 5));
  return pose;
}

absl::Status BindPose(Statement* statement, int first, const core::Pose& pose) {
  const double values[7] = {pose.translation.x(), pose.translation.y(), pose.translation.z(),
                            pose.rotation.x(),    pose.rotation.y(),    pose.rotation.z(),
                            pose.rotation.w()};
  for (int i = 0; i < 7; ++i) STORAGE_RETURN_IF_ERROR(statement->Bind(first + i, values[i]));
  return absl::OkStatus();
}

MapRecord MapFromRow(const Statement& row) {
  MapRecord map;
  map.id = row.ColumnInt64(0);
  map.name = row.ColumnText(1);
  map.description = row.ColumnText(2);
  map.created_ns = row.ColumnInt64(3);
  map.settings.registration_method = row.ColumnText(4);
  map.settings.tile_edge_m = row.ColumnDouble(5);
  map.settings.voxel_leaf_m = row.ColumnDouble(6);
  map.settings.history_keep_versions = row.ColumnInt64(7);
  return map;
}

}  // namespace internal

namespace {

using internal::Annotate;
using internal::BindPose;
using internal::kMapColumns;
using internal::MapFromRow;
using internal::NowNs;
using internal::PoseFromColumns;

using internal::kMigrations;

static_assert(kMigrations[std::size(kMigrations) - 1].version == kSchemaVersion,
              "the last migration in storage/sqlite/schema/ must produce kSchemaVersion");

// Reads meta.schema_version; 0 for an empty database (nothing applied yet).
absl::StatusOr<int> ReadSchemaVersion(Database* db) {
  STORAGE_ASSIGN_OR_RETURN(
      Statement * has_meta,
      db->Cached("SELECT COUNT(*) FROM sqlite_schema WHERE type = 'table' AND name = 'meta'"));
  ScopedReset reset_meta(has_meta);
  STORAGE_ASSIGN_OR_RETURN(bool row, has_meta->Step());
  if (row && has_meta->ColumnInt64(0) == 0) {
    STORAGE_ASSIGN_OR_RETURN(const int64_t tables,
                             db->QueryInt64("SELECT COUNT(*) FROM sqlite_schema WHERE type = "
                                            "'table' AND name NOT LIKE 'sqlite_%'"));
    if (tables > 0) {
      return absl::FailedPreconditionError(
          absl::StrCat("'", db->path(),
                       "' is an SQLite database but not a hybridmap one (it has tables but no "
                       "meta table); point hybridmapd at another file"));
    }
    return 0;
  }
  STORAGE_ASSIGN_OR_RETURN(Statement * get,
                           db->Cached("SELECT value FROM meta WHERE key = 'schema_version'"));
  ScopedReset reset_get(get);
  STORAGE_ASSIGN_OR_RETURN(row, get->Step());
  int version = 0;
  if (!row || !absl::SimpleAtoi(get->ColumnText(0), &version) || version < 1) {
    return absl::DataLossError(absl::StrCat("'", db->path(),
                                            "': meta.schema_version is missing or not a "
                                            "positive integer"));
  }
  return version;
}

absl::Status CheckNotNewer(int version, const std::string& path) {
  if (version <= kSchemaVersion) return absl::OkStatus();
  return absl::FailedPreconditionError(
      absl::StrCat("database schema version ", version, " is newer than this hybridmapd supports (",
                   kSchemaVersion, "); upgrade hybridmapd (database '", path, "')"));
}

// Applies every migration above the stored version, each in its own IMMEDIATE transaction that
// also writes the new version, so a crash leaves the database at one of the versions.
// `known_version` was read without a lock; migrations at or below it are skipped without taking
// the write lock, so opening an up-to-date database never waits for another writer.
absl::Status Migrate(Database* db, int known_version) {
  for (const internal::Migration& migration : kMigrations) {
    if (migration.version <= known_version) continue;
    STORAGE_ASSIGN_OR_RETURN(Transaction txn,
                             Transaction::Begin(db, Transaction::Mode::kImmediate));
    // Re-read under the write lock: another process may have migrated meanwhile.
    STORAGE_ASSIGN_OR_RETURN(const int version, ReadSchemaVersion(db));
    STORAGE_RETURN_IF_ERROR(CheckNotNewer(version, db->path()));
    if (version >= migration.version) continue;  // rolls back an empty transaction
    if (version != migration.version - 1) {
      return absl::InternalError(absl::StrCat("migration ", migration.file, " expects version ",
                                              migration.version - 1, ", found ", version));
    }
    absl::Status applied = db->Exec(migration.sql);
    if (!applied.ok()) {
      return absl::Status(applied.code(), absl::StrCat("applying schema migration ", migration.file,
                                                       ": ", applied.message()));
    }
    STORAGE_ASSIGN_OR_RETURN(Statement set, db->Prepare("INSERT INTO meta(key, value) VALUES "
                                                        "('schema_version', ?) ON CONFLICT(key) DO "
                                                        "UPDATE SET value = excluded.value"));
    STORAGE_RETURN_IF_ERROR(set.BindAll(std::to_string(migration.version)));
    STORAGE_RETURN_IF_ERROR(set.Run());
    STORAGE_RETURN_IF_ERROR(txn.Commit());
  }
  return absl::OkStatus();
}

absl::Status Configure(Database* db, const SqliteOptions& options) {
  STORAGE_RETURN_IF_ERROR(
      db->Exec(absl::StrCat("PRAGMA busy_timeout = ", std::max(0, options.busy_timeout_ms))));
  STORAGE_RETURN_IF_ERROR(db->Exec("PRAGMA foreign_keys = ON"));
  STORAGE_ASSIGN_OR_RETURN(const int64_t fk, db->QueryInt64("PRAGMA foreign_keys"));
  if (fk != 1) return absl::InternalError("this SQLite build cannot enforce foreign keys");
  return absl::OkStatus();
}

absl::Status ConfigureWriter(Database* db, const SqliteOptions& options) {
  STORAGE_ASSIGN_OR_RETURN(const std::string mode, db->QueryText("PRAGMA journal_mode = WAL"));
  if (mode != "wal" && !(options.path == ":memory:" && mode == "memory")) {
    return absl::FailedPreconditionError(absl::StrCat(
        "'", options.path, "': cannot switch to WAL mode (journal_mode is ", mode, ")"));
  }
  return db->Exec(options.synchronous_full ? "PRAGMA synchronous = FULL"
                                           : "PRAGMA synchronous = NORMAL");
}

// Columns of a scan row, in ScanFromRow's order. `%PAYLOAD%` is replaced by the payload or X''.
constexpr absl::string_view kScanColumns =
    "sc.id, m.name, r.name, s.name, sc.seq, sc.stamp_ns, sc.received_ns, sc.sensor_kind, "
    "sc.odom_tx, sc.odom_ty, sc.odom_tz, sc.odom_qx, sc.odom_qy, sc.odom_qz, sc.odom_qw, "
    "sc.ext_tx, sc.ext_ty, sc.ext_tz, sc.ext_qx, sc.ext_qy, sc.ext_qz, sc.ext_qw, "
    "sc.codec, sc.codec_version, sc.point_count, sc.quantization_bits, sc.has_intensity, "
    "s.own_odom_frame, sc.payload_crc32, ";

ScanRecord ScanFromRow(const Statement& row) {
  ScanRecord scan;
  scan.id = row.ColumnInt64(0);
  scan.map_name = row.ColumnText(1);
  scan.robot_name = row.ColumnText(2);
  scan.session_name = row.ColumnText(3);
  scan.seq = static_cast<uint64_t>(row.ColumnInt64(4));
  scan.stamp_ns = row.ColumnInt64(5);
  scan.received_ns = row.ColumnInt64(6);
  scan.sensor_kind = static_cast<int>(row.ColumnInt64(7));
  scan.odom_pose = PoseFromColumns(row, 8);
  scan.extrinsic = PoseFromColumns(row, 15);
  scan.codec = row.ColumnText(22);
  scan.codec_version = row.ColumnText(23);
  scan.point_count = static_cast<uint32_t>(row.ColumnInt64(24));
  scan.quantization_bits = static_cast<int>(row.ColumnInt64(25));
  scan.has_intensity = row.ColumnInt64(26) != 0;
  scan.own_odom_frame = row.ColumnInt64(27) != 0;
  scan.payload_crc32 = static_cast<uint32_t>(row.ColumnInt64(28));
  scan.payload = row.ColumnBlob(29);
  return scan;
}

// Per-session aggregates over the session's scans (served by the (session_id, seq) index).
constexpr absl::string_view kSessionColumns =
    "s.name, r.name, "
    "(SELECT COUNT(*) FROM scans WHERE session_id = s.id), "
    "(SELECT COALESCE(MAX(seq), 0) FROM scans WHERE session_id = s.id), "
    "(SELECT stamp_ns FROM scans WHERE session_id = s.id ORDER BY seq ASC LIMIT 1), "
    "(SELECT stamp_ns FROM scans WHERE session_id = s.id ORDER BY seq DESC LIMIT 1), "
    "s.own_odom_frame, s.fingerprint, s.owner, "
    // The first gap: seq 1, else the lowest stored seq whose successor is not stored.
    "(SELECT CASE WHEN NOT EXISTS (SELECT 1 FROM scans WHERE session_id = s.id AND seq = 1) "
    "THEN 1 ELSE (SELECT MIN(a.seq) + 1 FROM scans a WHERE a.session_id = s.id AND NOT EXISTS "
    "(SELECT 1 FROM scans b WHERE b.session_id = s.id AND b.seq = a.seq + 1)) END) "
    "FROM sessions s JOIN robots r ON r.id = s.robot_id ";

SessionRecord SessionFromRow(const Statement& row) {
  SessionRecord session;
  session.session_name = row.ColumnText(0);
  session.robot_name = row.ColumnText(1);
  session.scan_count = static_cast<uint64_t>(row.ColumnInt64(2));
  session.last_seq = static_cast<uint64_t>(row.ColumnInt64(3));
  session.first_stamp_ns = row.ColumnInt64(4);  // NULL reads as 0
  session.last_stamp_ns = row.ColumnInt64(5);
  session.own_odom_frame = row.ColumnInt64(6) != 0;
  session.fingerprint = row.ColumnText(7);
  session.owner = row.ColumnText(8);
  session.first_missing_seq = static_cast<uint64_t>(row.ColumnInt64(9));
  return session;
}

}  // namespace

absl::StatusOr<MapRecord> SqliteMapStore::Impl::CreateMap(const std::string& name,
                                                          const std::string& description,
                                                          const MapSettings& settings) {
  if (name.empty()) return absl::InvalidArgumentError("map name is empty");
  STORAGE_RETURN_IF_ERROR(internal::ValidateMapSettings(settings));
  absl::MutexLock lock(&mu_);
  STORAGE_ASSIGN_OR_RETURN(
      Statement * insert,
      db_->Cached("INSERT INTO maps(name, description, created_ns, registration_method, "
                  "tile_edge_m, voxel_leaf_m, history_keep_versions) VALUES (?,?,?,?,?,?,?)"));
  ScopedReset reset(insert);
  MapRecord map{0, name, description, NowNs(), settings};
  STORAGE_RETURN_IF_ERROR(insert->BindAll(map.name, map.description, map.created_ns,
                                          settings.registration_method, settings.tile_edge_m,
                                          settings.voxel_leaf_m, settings.history_keep_versions));
  const absl::Status status = insert->Run();
  if (absl::IsAlreadyExists(status)) {
    return absl::AlreadyExistsError(absl::StrCat("map '", name, "' already exists"));
  }
  STORAGE_RETURN_IF_ERROR(status);
  map.id = db_->LastInsertRowId();
  return map;
}

absl::Status SqliteMapStore::Impl::SetMapSettings(const std::string& map_name,
                                                  const MapSettings& settings) {
  STORAGE_RETURN_IF_ERROR(internal::ValidateMapSettings(settings));
  absl::MutexLock lock(&mu_);
  STORAGE_ASSIGN_OR_RETURN(Transaction txn,
                           Transaction::Begin(db_.get(), Transaction::Mode::kImmediate));
  STORAGE_ASSIGN_OR_RETURN(const MapRecord map, GetMapLocked(map_name));
  STORAGE_ASSIGN_OR_RETURN(const VersionBounds bounds, VersionBoundsLocked(map.id));
  STORAGE_RETURN_IF_ERROR(internal::CheckSettingsChange(map, settings, bounds.latest));
  STORAGE_ASSIGN_OR_RETURN(
      Statement * update,
      db_->Cached("UPDATE maps SET registration_method = ?, tile_edge_m = ?, voxel_leaf_m = ?, "
                  "history_keep_versions = ? WHERE id = ?"));
  ScopedReset reset(update);
  STORAGE_RETURN_IF_ERROR(update->BindAll(settings.registration_method, settings.tile_edge_m,
                                          settings.voxel_leaf_m, settings.history_keep_versions,
                                          map.id));
  STORAGE_RETURN_IF_ERROR(update->Run());
  return txn.Commit();
}

absl::StatusOr<MapDeletion> SqliteMapStore::Impl::DeleteMap(const std::string& map_name) {
  absl::MutexLock lock(&mu_);
  STORAGE_ASSIGN_OR_RETURN(Transaction txn,
                           Transaction::Begin(db_.get(), Transaction::Mode::kImmediate));
  STORAGE_ASSIGN_OR_RETURN(const MapRecord map, GetMapLocked(map_name));
  MapDeletion deleted;
  for (const internal::MapTable& t : internal::kMapTables) {
    STORAGE_ASSIGN_OR_RETURN(
        Statement * remove,
        db_->Cached(absl::StrCat("DELETE FROM ", t.table, " WHERE ", t.column, " = ?")));
    ScopedReset reset(remove);
    STORAGE_RETURN_IF_ERROR(remove->BindAll(map.id));
    STORAGE_RETURN_IF_ERROR(remove->Run());
    if (t.count != nullptr) deleted.*t.count = static_cast<uint64_t>(db_->Changes());
  }
  STORAGE_RETURN_IF_ERROR(txn.Commit());
  return deleted;
}

absl::StatusOr<std::vector<MapRecord>> SqliteMapStore::Impl::ListMaps() {
  absl::MutexLock lock(&mu_);
  STORAGE_ASSIGN_OR_RETURN(Statement * list, db_->Cached(absl::StrCat("SELECT ", kMapColumns,
                                                                      " FROM maps ORDER BY name")));
  ScopedReset reset(list);
  std::vector<MapRecord> maps;
  while (true) {
    STORAGE_ASSIGN_OR_RETURN(const bool row, list->Step());
    if (!row) break;
    maps.push_back(MapFromRow(*list));
  }
  return maps;
}

absl::StatusOr<MapRecord> SqliteMapStore::Impl::GetMap(const std::string& name) {
  absl::MutexLock lock(&mu_);
  return GetMapLocked(name);
}

absl::StatusOr<MapRecord> SqliteMapStore::Impl::GetMapLocked(const std::string& name) {
  STORAGE_ASSIGN_OR_RETURN(Statement * get, db_->Cached(absl::StrCat("SELECT ", kMapColumns,
                                                                     " FROM maps WHERE name = ?")));
  ScopedReset reset(get);
  STORAGE_RETURN_IF_ERROR(get->BindAll(name));
  STORAGE_ASSIGN_OR_RETURN(const bool row, get->Step());
  if (!row) return internal::MapNotFound(name);
  return MapFromRow(*get);
}

absl::StatusOr<int64_t> SqliteMapStore::Impl::SessionIdLocked(const MapRecord& map,
                                                              const std::string& session_name) {
  STORAGE_ASSIGN_OR_RETURN(Statement * get,
                           db_->Cached("SELECT id FROM sessions WHERE map_id = ? AND name = ?"));
  ScopedReset reset(get);
  STORAGE_RETURN_IF_ERROR(get->BindAll(map.id, session_name));
  STORAGE_ASSIGN_OR_RETURN(const bool row, get->Step());
  if (!row) return internal::SessionNotFound(map.name, session_name);
  return get->ColumnInt64(0);
}

absl::StatusOr<InsertResult> SqliteMapStore::Impl::InsertScan(const ScanRecord& scan) {
  STORAGE_RETURN_IF_ERROR(internal::ValidateScan(scan));
  absl::MutexLock lock(&mu_);
  return InsertScanLocked(scan);
}

absl::StatusOr<int64_t> SqliteMapStore::Impl::GetOrCreateRobotLocked(const std::string& name,
                                                                     int64_t now_ns) {
  STORAGE_ASSIGN_OR_RETURN(Statement * get, db_->Cached("SELECT id FROM robots WHERE name = ?"));
  ScopedReset reset_get(get);
  STORAGE_RETURN_IF_ERROR(get->BindAll(name));
  STORAGE_ASSIGN_OR_RETURN(const bool row, get->Step());
  if (row) return get->ColumnInt64(0);
  STORAGE_ASSIGN_OR_RETURN(Statement * insert,
                           db_->Cached("INSERT INTO robots(name, created_ns) VALUES (?, ?)"));
  ScopedReset reset_insert(insert);
  STORAGE_RETURN_IF_ERROR(insert->BindAll(name, now_ns));
  STORAGE_RETURN_IF_ERROR(insert->Run());
  return db_->LastInsertRowId();
}

absl::StatusOr<InsertResult> SqliteMapStore::Impl::InsertScanLocked(const ScanRecord& scan) {
  const int64_t now_ns = NowNs();
  STORAGE_ASSIGN_OR_RETURN(Transaction txn,
                           Transaction::Begin(db_.get(), Transaction::Mode::kImmediate));
  STORAGE_ASSIGN_OR_RETURN(const MapRecord map, GetMapLocked(scan.map_name));
  const auto seq = static_cast<int64_t>(scan.seq);

  STORAGE_ASSIGN_OR_RETURN(
      Statement * find_session,
      db_->Cached("SELECT s.id, r.name, (SELECT MAX(seq) FROM scans WHERE session_id = s.id), "
                  "s.own_odom_frame, s.fingerprint, s.owner FROM sessions s "
                  "JOIN robots r ON r.id = s.robot_id WHERE s.map_id = ? AND s.name = ?"));
  ScopedReset reset_find(find_session);
  STORAGE_RETURN_IF_ERROR(find_session->BindAll(map.id, scan.session_name));
  STORAGE_ASSIGN_OR_RETURN(const bool session_exists, find_session->Step());
  int64_t session_id = 0;
  if (session_exists) {
    session_id = find_session->ColumnInt64(0);
    const std::string bound_robot = find_session->ColumnText(1);
    const bool has_scans = !find_session->ColumnIsNull(2);
    const int64_t max_seq = find_session->ColumnInt64(2);
    STORAGE_RETURN_IF_ERROR(internal::CheckSessionBinding(
        scan, {bound_robot, find_session->ColumnInt64(3) != 0, find_session->ColumnText(4),
               find_session->ColumnText(5)}));
    STORAGE_ASSIGN_OR_RETURN(Statement * find_scan,
                             db_->Cached("SELECT id FROM scans WHERE session_id = ? AND seq = ?"));
    ScopedReset reset_scan(find_scan);
    STORAGE_RETURN_IF_ERROR(find_scan->BindAll(session_id, seq));
    STORAGE_ASSIGN_OR_RETURN(const bool stored, find_scan->Step());
    if (stored) return InsertResult{find_scan->ColumnInt64(0), true};  // txn rolls back
    if (has_scans && seq < max_seq) return internal::SeqBelowLast(scan, max_seq);
    STORAGE_RETURN_IF_ERROR(internal::CheckSeqAdvance(scan, has_scans ? max_seq : 0));
  } else {
    STORAGE_RETURN_IF_ERROR(internal::CheckSeqAdvance(scan, 0));
    STORAGE_ASSIGN_OR_RETURN(const int64_t robot_id,
                             GetOrCreateRobotLocked(scan.robot_name, now_ns));
    STORAGE_ASSIGN_OR_RETURN(
        Statement * insert_session,
        db_->Cached("INSERT INTO sessions(map_id, robot_id, name, created_ns, own_odom_frame, "
                    "fingerprint, owner) VALUES (?,?,?,?,?,?,?)"));
    ScopedReset reset_session(insert_session);
    STORAGE_RETURN_IF_ERROR(insert_session->BindAll(map.id, robot_id, scan.session_name, now_ns,
                                                    scan.own_odom_frame, scan.session_fingerprint,
                                                    scan.session_owner));
    STORAGE_RETURN_IF_ERROR(insert_session->Run());
    session_id = db_->LastInsertRowId();
  }

  STORAGE_ASSIGN_OR_RETURN(
      Statement * insert,
      db_->Cached("INSERT INTO scans(map_id, session_id, seq, stamp_ns, received_ns, sensor_kind, "
                  "odom_tx, odom_ty, odom_tz, odom_qx, odom_qy, odom_qz, odom_qw, "
                  "ext_tx, ext_ty, ext_tz, ext_qx, ext_qy, ext_qz, ext_qw, "
                  "codec, codec_version, point_count, quantization_bits, has_intensity, "
                  "payload_crc32, payload_bytes, payload) VALUES "
                  "(?,?,?,?,?,?, ?,?,?,?,?,?,?, ?,?,?,?,?,?,?, ?,?,?,?,?, ?,?,?)"));
  ScopedReset reset_insert(insert);
  STORAGE_RETURN_IF_ERROR(insert->BindAll(map.id, session_id, seq, scan.stamp_ns,
                                          scan.received_ns != 0 ? scan.received_ns : now_ns,
                                          scan.sensor_kind));
  STORAGE_RETURN_IF_ERROR(BindPose(insert, 7, scan.odom_pose));
  STORAGE_RETURN_IF_ERROR(BindPose(insert, 14, scan.extrinsic));
  STORAGE_RETURN_IF_ERROR(insert->Bind(21, scan.codec));
  STORAGE_RETURN_IF_ERROR(insert->Bind(22, scan.codec_version));
  STORAGE_RETURN_IF_ERROR(insert->Bind(23, scan.point_count));
  STORAGE_RETURN_IF_ERROR(insert->Bind(24, scan.quantization_bits));
  STORAGE_RETURN_IF_ERROR(insert->Bind(25, scan.has_intensity));
  STORAGE_RETURN_IF_ERROR(insert->Bind(26, scan.payload_crc32));
  STORAGE_RETURN_IF_ERROR(insert->Bind(27, static_cast<int64_t>(scan.payload.size())));
  STORAGE_RETURN_IF_ERROR(insert->Bind(28, Blob{scan.payload}));
  STORAGE_RETURN_IF_ERROR(
      Annotate(insert->Run(),
               absl::StrCat("storing seq ", scan.seq, " of session '", scan.session_name, "'")));
  const int64_t scan_id = db_->LastInsertRowId();
  STORAGE_RETURN_IF_ERROR(txn.Commit());
  return InsertResult{scan_id, false};
}

absl::StatusOr<SessionRecord> SqliteMapStore::Impl::GetSession(const std::string& map_name,
                                                               const std::string& session_name) {
  absl::MutexLock lock(&mu_);
  STORAGE_ASSIGN_OR_RETURN(Transaction txn,
                           Transaction::Begin(db_.get(), Transaction::Mode::kDeferred));
  STORAGE_ASSIGN_OR_RETURN(const MapRecord map, GetMapLocked(map_name));
  STORAGE_ASSIGN_OR_RETURN(
      Statement * get,
      db_->Cached(absl::StrCat("SELECT ", kSessionColumns, "WHERE s.map_id = ? AND s.name = ?")));
  ScopedReset reset(get);
  STORAGE_RETURN_IF_ERROR(get->BindAll(map.id, session_name));
  STORAGE_ASSIGN_OR_RETURN(const bool row, get->Step());
  if (!row) return internal::SessionNotFound(map_name, session_name);
  SessionRecord session = SessionFromRow(*get);
  return session;  // the read transaction ends (rolls back) with nothing to undo
}

absl::StatusOr<MapStats> SqliteMapStore::Impl::GetMapStats(const std::string& map_name) {
  absl::MutexLock lock(&mu_);
  // One read snapshot for every query, so the numbers agree with each other.
  STORAGE_ASSIGN_OR_RETURN(Transaction txn,
                           Transaction::Begin(db_.get(), Transaction::Mode::kDeferred));
  MapStats stats;
  STORAGE_ASSIGN_OR_RETURN(stats.map, GetMapLocked(map_name));
  {
    STORAGE_ASSIGN_OR_RETURN(
        Statement * totals,
        db_->Cached("SELECT COUNT(*), COALESCE(SUM(payload_bytes), 0), "
                    "COALESCE(SUM(point_count), 0) FROM scans WHERE map_id = ?"));
    ScopedReset reset(totals);
    STORAGE_RETURN_IF_ERROR(totals->BindAll(stats.map.id));
    STORAGE_ASSIGN_OR_RETURN(const bool row, totals->Step());
    if (!row) return absl::InternalError("no row from the scan totals query");
    stats.scans = static_cast<uint64_t>(totals->ColumnInt64(0));
    stats.payload_bytes = static_cast<uint64_t>(totals->ColumnInt64(1));
    stats.points = static_cast<uint64_t>(totals->ColumnInt64(2));
  }
  {
    STORAGE_ASSIGN_OR_RETURN(
        Statement * robots,
        db_->Cached("SELECT name FROM robots WHERE id IN "
                    "(SELECT robot_id FROM sessions WHERE map_id = ?) ORDER BY name"));
    ScopedReset reset(robots);
    STORAGE_RETURN_IF_ERROR(robots->BindAll(stats.map.id));
    while (true) {
      STORAGE_ASSIGN_OR_RETURN(const bool row, robots->Step());
      if (!row) break;
      stats.robot_names.push_back(robots->ColumnText(0));
    }
  }
  {
    STORAGE_ASSIGN_OR_RETURN(Statement * sessions,
                             db_->Cached(absl::StrCat("SELECT ", kSessionColumns,
                                                      "WHERE s.map_id = ? ORDER BY s.name")));
    ScopedReset reset(sessions);
    STORAGE_RETURN_IF_ERROR(sessions->BindAll(stats.map.id));
    while (true) {
      STORAGE_ASSIGN_OR_RETURN(const bool row, sessions->Step());
      if (!row) break;
      stats.session_list.push_back(SessionFromRow(*sessions));
    }
  }
  stats.robots = stats.robot_names.size();
  stats.sessions = stats.session_list.size();
  STORAGE_ASSIGN_OR_RETURN(const VersionBounds bounds, VersionBoundsLocked(stats.map.id));
  stats.latest_version = bounds.latest;
  stats.oldest_version = bounds.oldest;
  STORAGE_ASSIGN_OR_RETURN(const RegistrationCounts counts, RegistrationCountsLocked(stats.map.id));
  stats.registered = counts.registered;
  stats.unregistered = counts.unregistered;
  stats.pending = counts.pending;
  return stats;
}

absl::StatusOr<std::vector<ScanRecord>> SqliteMapStore::Impl::ListScans(
    const std::string& map_name, const std::string& session_name, bool with_payload) {
  absl::MutexLock lock(&mu_);
  STORAGE_ASSIGN_OR_RETURN(Transaction txn,
                           Transaction::Begin(db_.get(), Transaction::Mode::kDeferred));
  STORAGE_ASSIGN_OR_RETURN(const MapRecord map, GetMapLocked(map_name));
  int64_t session_id = 0;
  if (!session_name.empty()) {
    STORAGE_ASSIGN_OR_RETURN(session_id, SessionIdLocked(map, session_name));
  }
  const std::string sql = absl::StrCat(
      "SELECT ", kScanColumns, with_payload ? "sc.payload" : "X''",
      " FROM scans sc JOIN sessions s ON s.id = sc.session_id JOIN robots r ON r.id = s.robot_id"
      " JOIN maps m ON m.id = sc.map_id WHERE sc.map_id = ?",
      session_name.empty() ? "" : " AND sc.session_id = ?", " ORDER BY sc.id");
  STORAGE_ASSIGN_OR_RETURN(Statement * list, db_->Cached(sql));
  ScopedReset reset(list);
  STORAGE_RETURN_IF_ERROR(list->Bind(1, map.id));
  if (!session_name.empty()) STORAGE_RETURN_IF_ERROR(list->Bind(2, session_id));
  std::vector<ScanRecord> scans;
  while (true) {
    STORAGE_ASSIGN_OR_RETURN(const bool row, list->Step());
    if (!row) break;
    scans.push_back(ScanFromRow(*list));
  }
  return scans;
}

absl::StatusOr<std::vector<ScanRecord>> SqliteMapStore::Impl::ListScansById(
    const std::string& map_name, const std::vector<int64_t>& ids) {
  absl::MutexLock lock(&mu_);
  STORAGE_ASSIGN_OR_RETURN(Transaction txn,
                           Transaction::Begin(db_.get(), Transaction::Mode::kDeferred));
  STORAGE_ASSIGN_OR_RETURN(const MapRecord map, GetMapLocked(map_name));
  const std::string sql = absl::StrCat(
      "SELECT ", kScanColumns, "sc.payload",
      " FROM scans sc JOIN sessions s ON s.id = sc.session_id JOIN robots r ON r.id = s.robot_id"
      " JOIN maps m ON m.id = sc.map_id WHERE sc.map_id = ? AND sc.id = ?");
  STORAGE_ASSIGN_OR_RETURN(Statement * get, db_->Cached(sql));
  std::vector<ScanRecord> scans;
  for (int64_t id : ids) {
    ScopedReset reset(get);
    STORAGE_RETURN_IF_ERROR(get->Bind(1, map.id));
    STORAGE_RETURN_IF_ERROR(get->Bind(2, id));
    STORAGE_ASSIGN_OR_RETURN(const bool row, get->Step());
    if (row) scans.push_back(ScanFromRow(*get));
  }
  return scans;
}

namespace {

// The first column of every row `sql` answers.
absl::StatusOr<std::vector<std::string>> ReadTextRows(Database* db, absl::string_view sql) {
  STORAGE_ASSIGN_OR_RETURN(Statement statement, db->Prepare(sql));
  std::vector<std::string> rows;
  while (true) {
    STORAGE_ASSIGN_OR_RETURN(const bool row, statement.Step());
    if (!row) return rows;
    rows.push_back(statement.ColumnText(0));
  }
}

}  // namespace

absl::StatusOr<std::string> SqliteMapStore::Impl::IntegrityCheck() {
  absl::MutexLock lock(&mu_);
  STORAGE_ASSIGN_OR_RETURN(Statement check, db_->Prepare("PRAGMA integrity_check"));
  std::vector<std::string> lines;
  while (true) {
    STORAGE_ASSIGN_OR_RETURN(const bool row, check.Step());
    if (!row) break;
    lines.push_back(check.ColumnText(0));
  }
  STORAGE_ASSIGN_OR_RETURN(Statement fk_check, db_->Prepare("PRAGMA foreign_key_check"));
  STORAGE_ASSIGN_OR_RETURN(const bool fk_violation, fk_check.Step());
  if (fk_violation) {
    if (lines.size() == 1 && lines[0] == "ok") lines.clear();
    lines.push_back(absl::StrCat("foreign key violation in table ", fk_check.ColumnText(0),
                                 " rowid ", fk_check.ColumnInt64(1)));
  }
  return absl::StrJoin(lines, "\n");
}

absl::StatusOr<std::string> SqliteMapStore::Impl::QuickCheck(std::chrono::milliseconds budget) {
  using Clock = std::chrono::steady_clock;
  absl::MutexLock lock(&mu_);
  Clock::time_point deadline = Clock::now() + budget;
  // Asked every kProgressSteps virtual machine steps: a non-zero answer interrupts the statement.
  constexpr int kProgressSteps = 10'000;
  sqlite3_progress_handler(
      db_->handle(), kProgressSteps,
      [](void* at) { return Clock::now() >= *static_cast<Clock::time_point*>(at) ? 1 : 0; },
      &deadline);
  absl::StatusOr<std::vector<std::string>> lines = ReadTextRows(db_.get(), "PRAGMA quick_check");
  sqlite3_progress_handler(db_->handle(), 0, nullptr, nullptr);
  if (!lines.ok() && Clock::now() >= deadline) {
    return absl::DeadlineExceededError(
        absl::StrCat("PRAGMA quick_check did not finish within ", budget.count(), " ms"));
  }
  // A page so damaged that the check itself stops (SQLITE_CORRUPT) is its one finding.
  if (absl::IsDataLoss(lines.status())) return std::string(lines.status().message());
  if (!lines.ok()) return lines.status();
  return absl::StrJoin(*lines, "\n");
}

absl::StatusOr<int> SqliteMapStore::Impl::SchemaVersion() {
  absl::MutexLock lock(&mu_);
  return ReadSchemaVersion(db_.get());
}

// ---------------------------------------------------------------------------------------------

absl::StatusOr<std::unique_ptr<SqliteMapStore>> SqliteMapStore::Open(const SqliteOptions& options) {
  if (options.path.empty()) return absl::InvalidArgumentError("map store path is empty");
  std::error_code error;
  if (options.read_only && options.path != ":memory:" &&
      !std::filesystem::exists(options.path, error)) {
    return absl::NotFoundError(
        absl::StrCat("map store '", options.path, "' does not exist (opened read-only)"));
  }
  STORAGE_ASSIGN_OR_RETURN(std::unique_ptr<Database> db,
                           Database::Open(options.path, {options.read_only, true}));
  const std::string context = absl::StrCat("opening map store '", options.path, "'");
  STORAGE_RETURN_IF_ERROR(Annotate(Configure(db.get(), options), context));
  // Check the version before anything writes to the file (journal mode, migrations).
  // A file that is not SQLite at all fails here with DATA_LOSS ("file is not a database").
  absl::StatusOr<int> version = ReadSchemaVersion(db.get());
  STORAGE_RETURN_IF_ERROR(Annotate(version.status(), context));
  STORAGE_RETURN_IF_ERROR(CheckNotNewer(*version, options.path));
  if (options.read_only) {
    if (*version < kSchemaVersion) {
      return absl::FailedPreconditionError(
          absl::StrCat("database schema version ", *version, " of '", options.path,
                       "' is older than this hybridmapd needs (", kSchemaVersion,
                       "); open it read-write once to migrate it"));
    }
    STORAGE_RETURN_IF_ERROR(db->Exec("PRAGMA query_only = ON"));
  } else {
    if (db->ReadOnly()) {
      return absl::FailedPreconditionError(absl::StrCat(
          "database '", options.path,
          "' can only be read (its file permissions, an immutable attribute (lsattr) or a "
          "read-only mount): the writer needs to write it; make it writable, or serve a copy"));
    }
    STORAGE_RETURN_IF_ERROR(Annotate(ConfigureWriter(db.get(), options), context));
    STORAGE_RETURN_IF_ERROR(Annotate(Migrate(db.get(), *version), context));
  }
  return std::unique_ptr<SqliteMapStore>(
      new SqliteMapStore(std::make_unique<Impl>(std::move(db), options)));
}

SqliteMapStore::SqliteMapStore(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
SqliteMapStore::~SqliteMapStore() = default;

absl::StatusOr<MapRecord> SqliteMapStore::CreateMap(const std::string& name,
                                                    const std::string& description,
                                                    const MapSettings& settings) {
  return impl_->CreateMap(name, description, settings);
}
absl::Status SqliteMapStore::SetMapSettings(const std::string& map_name,
                                            const MapSettings& settings) {
  return impl_->SetMapSettings(map_name, settings);
}
absl::StatusOr<std::vector<MapRecord>> SqliteMapStore::ListMaps() { return impl_->ListMaps(); }
absl::StatusOr<MapDeletion> SqliteMapStore::DeleteMap(const std::string& map_name) {
  return impl_->DeleteMap(map_name);
}
absl::StatusOr<MapRecord> SqliteMapStore::GetMap(const std::string& name) {
  return impl_->GetMap(name);
}
absl::StatusOr<InsertResult> SqliteMapStore::InsertScan(const ScanRecord& scan) {
  return impl_->InsertScan(scan);
}
absl::StatusOr<SessionRecord> SqliteMapStore::GetSession(const std::string& map_name,
                                                         const std::string& session_name) {
  return impl_->GetSession(map_name, session_name);
}
absl::StatusOr<MapStats> SqliteMapStore::GetMapStats(const std::string& map_name) {
  return impl_->GetMapStats(map_name);
}
absl::StatusOr<std::vector<ScanRecord>> SqliteMapStore::ListScans(const std::string& map_name,
                                                                  const std::string& session_name,
                                                                  bool with_payload) {
  return impl_->ListScans(map_name, session_name, with_payload);
}
absl::StatusOr<std::vector<ScanRecord>> SqliteMapStore::ListScansById(
    const std::string& map_name, const std::vector<int64_t>& ids) {
  return impl_->ListScansById(map_name, ids);
}
absl::StatusOr<std::string> SqliteMapStore::IntegrityCheck() { return impl_->IntegrityCheck(); }
absl::StatusOr<std::string> SqliteMapStore::QuickCheck(std::chrono::milliseconds budget) {
  return impl_->QuickCheck(budget);
}
absl::StatusOr<int> SqliteMapStore::SchemaVersion() { return impl_->SchemaVersion(); }

absl::StatusOr<std::unique_ptr<MapStore>> SqliteBackend::Open(bool read_only) const {
  SqliteOptions options = options_;
  options.read_only = read_only;
  absl::StatusOr<std::unique_ptr<SqliteMapStore>> store = SqliteMapStore::Open(options);
  if (!store.ok()) return store.status();
  return std::unique_ptr<MapStore>(std::move(*store));
}

}  // namespace hybridmap::storage
