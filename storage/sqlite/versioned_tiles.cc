// MapStore: map versions, copy-on-write tiles and registration results (schema v2).
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <set>
#include <string>
#include <utility>
#include <vector>

#include "absl/status/status.h"
#include "absl/strings/str_cat.h"
#include "core/content_hash.h"
#include "storage/sqlite/sqlite.h"
#include "storage/sqlite/sqlite_map_store.h"
#include "storage/sqlite/sqlite_map_store_impl.h"
#include "storage/status_macros.h"

namespace hybridmap::storage {
namespace {

using internal::Annotate;
using internal::BindPose;
using internal::HashFromSql;
using internal::HashToSql;
using internal::kPartColumns;
using internal::NowNs;
using internal::PoseFromColumns;
using internal::ResolveVersion;
using internal::ValidateCommit;
using internal::ValidateKey;
using internal::VersionBounds;

absl::Status BindKey(Statement* statement, int first, int64_t map_id, const core::TileKey& key) {
  STORAGE_RETURN_IF_ERROR(statement->Bind(first, map_id));
  STORAGE_RETURN_IF_ERROR(statement->Bind(first + 1, static_cast<int64_t>(key.layer)));
  STORAGE_RETURN_IF_ERROR(statement->Bind(first + 2, key.lod));
  STORAGE_RETURN_IF_ERROR(statement->Bind(first + 3, key.ix));
  STORAGE_RETURN_IF_ERROR(statement->Bind(first + 4, key.iy));
  return statement->Bind(first + 5, key.iz);
}

using internal::TileAssembler;

// Adds the part row at `first` (columns: part, valid_from, codec, codec_version, point_count,
// content_hash, payload) to `tile`.
void AddPartRow(const Statement& row, int first, TileAssembler* tile) {
  TilePart part;
  part.codec = row.ColumnText(first + 2);
  part.codec_version = row.ColumnText(first + 3);
  part.point_count = static_cast<uint32_t>(row.ColumnInt64(first + 4));
  part.payload = row.ColumnBlob(first + 6);
  tile->Add(row.ColumnInt64(first), row.ColumnInt64(first + 1),
            HashFromSql(row.ColumnInt64(first + 5)), std::move(part));
}

// FROM and WHERE of the rows of one tile key (?1 map id, ?2..?6 the key) visible at a version:
// at the latest one its current rows (the partial index tiles_current: one row per part), else
// the rows of the key's history alive at ?7 (tiles_by_key). The indexes are named: without
// statistics SQLite's planner picks tiles_by_valid_from (map_id, valid_from) for the aggregate of
// GetTileInfos, i.e. it visits every row of the map written up to the version, per key.
std::string KeyRowsAt(bool latest) {
  constexpr absl::string_view kKey =
      "map_id = ?1 AND layer = ?2 AND lod = ?3 AND ix = ?4 AND iy = ?5 AND iz = ?6";
  return latest ? absl::StrCat(" FROM tiles INDEXED BY tiles_current WHERE ", kKey,
                               " AND valid_to IS NULL")
                : absl::StrCat(" FROM tiles INDEXED BY tiles_by_key WHERE ", kKey,
                               " AND valid_from <= ?7 AND (valid_to IS NULL OR valid_to > ?7)");
}

}  // namespace

// ---------------------------------------------------------------------------------------------
// Versions

absl::StatusOr<VersionBounds> SqliteMapStore::Impl::VersionBoundsLocked(int64_t map_id) {
  STORAGE_ASSIGN_OR_RETURN(
      Statement * get,
      db_->Cached("SELECT m.oldest_version, COALESCE((SELECT version FROM map_versions "
                  "WHERE map_id = m.id ORDER BY version DESC LIMIT 1), m.oldest_version) "
                  "FROM maps m WHERE m.id = ?"));
  ScopedReset reset(get);
  STORAGE_RETURN_IF_ERROR(get->BindAll(map_id));
  STORAGE_ASSIGN_OR_RETURN(const bool row, get->Step());
  if (!row) return absl::NotFoundError(absl::StrCat("map id ", map_id, " does not exist"));
  return VersionBounds{get->ColumnInt64(0), get->ColumnInt64(1)};
}

absl::StatusOr<core::Version> SqliteMapStore::Impl::VersionAtLocked(const MapRecord& map,
                                                                    core::Version version) {
  STORAGE_ASSIGN_OR_RETURN(const VersionBounds bounds, VersionBoundsLocked(map.id));
  return ResolveVersion(map.name, version, bounds);
}

absl::StatusOr<core::Version> SqliteMapStore::Impl::CommitVersion(const VersionCommit& commit) {
  STORAGE_RETURN_IF_ERROR(ValidateCommit(commit));
  absl::MutexLock lock(&mu_);
  return CommitLocked(commit);
}

absl::StatusOr<core::Version> SqliteMapStore::Impl::CommitLocked(const VersionCommit& commit) {
  const int64_t now_ns = NowNs();
  STORAGE_ASSIGN_OR_RETURN(Transaction txn,
                           Transaction::Begin(db_.get(), Transaction::Mode::kImmediate));
  STORAGE_ASSIGN_OR_RETURN(const MapRecord map, GetMapLocked(commit.map_name));
  STORAGE_ASSIGN_OR_RETURN(const VersionBounds bounds, VersionBoundsLocked(map.id));
  STORAGE_RETURN_IF_ERROR(internal::CheckExpectedLatest(commit, bounds.latest));
  const core::Version version = bounds.latest + 1;
  {
    STORAGE_ASSIGN_OR_RETURN(
        Statement * insert,
        db_->Cached("INSERT INTO map_versions(map_id, version, cause, created_ns, scan_id, "
                    "tiles_put, tiles_removed) VALUES (?,?,?,?,?,?,?)"));
    ScopedReset reset(insert);
    STORAGE_RETURN_IF_ERROR(insert->BindAll(map.id, version, commit.cause,
                                            commit.created_ns != 0 ? commit.created_ns : now_ns));
    STORAGE_RETURN_IF_ERROR(commit.scan_id != 0 ? insert->Bind(5, commit.scan_id)
                                                : insert->BindNull(5));
    STORAGE_RETURN_IF_ERROR(insert->Bind(6, commit.put_tiles.size()));
    STORAGE_RETURN_IF_ERROR(insert->Bind(7, commit.remove_tiles.size()));
    // A foreign key failure here: commit.scan_id is no scan of this map.
    STORAGE_RETURN_IF_ERROR(
        Annotate(insert->Run(), absl::StrCat("recording version ", version, " of map '", map.name,
                                             "' caused by scan ", commit.scan_id)));
  }
  for (const core::TileKey& key : commit.remove_tiles) {
    STORAGE_ASSIGN_OR_RETURN(const int64_t closed, CloseTileLocked(map.id, key, version));
    if (closed == 0) return internal::RemovedTileMissing(map, key, bounds.latest);
  }
  for (const TileWrite& tile : commit.put_tiles) {
    STORAGE_RETURN_IF_ERROR(CloseTileLocked(map.id, tile.key, version).status());
    STORAGE_RETURN_IF_ERROR(InsertTileLocked(map.id, tile, version));
  }
  for (const ScanRegistration& registration : commit.registrations) {
    STORAGE_RETURN_IF_ERROR(UpsertRegistrationLocked(map.id, registration, version, now_ns));
  }
  const int64_t keep = map.settings.history_keep_versions;
  if (keep > 0 && version - keep + 1 > bounds.oldest) {
    STORAGE_RETURN_IF_ERROR(
        CompactLocked(map, version - keep + 1, VersionBounds{bounds.oldest, version}).status());
  }
  if (commit.hybrid_source_version > 0) {  // schema v3: the hybrid pass's bookkeeping
    STORAGE_RETURN_IF_ERROR(RecordHybridPassLocked(map.id, commit.hybrid_source_version, version,
                                                   commit.hybrid_rebuild_ns, now_ns));
  }
  STORAGE_RETURN_IF_ERROR(txn.Commit());
  return version;
}

absl::StatusOr<int64_t> SqliteMapStore::Impl::CloseTileLocked(int64_t map_id,
                                                              const core::TileKey& key,
                                                              core::Version version) {
  STORAGE_ASSIGN_OR_RETURN(
      Statement * close,
      db_->Cached("UPDATE tiles SET valid_to = ?1 WHERE map_id = ?2 AND layer = ?3 AND lod = ?4 "
                  "AND ix = ?5 AND iy = ?6 AND iz = ?7 AND valid_to IS NULL"));
  ScopedReset reset(close);
  STORAGE_RETURN_IF_ERROR(close->Bind(1, version));
  STORAGE_RETURN_IF_ERROR(BindKey(close, 2, map_id, key));
  STORAGE_RETURN_IF_ERROR(close->Run());
  return db_->Changes();
}

absl::Status SqliteMapStore::Impl::InsertTileLocked(int64_t map_id, const TileWrite& tile,
                                                    core::Version version) {
  STORAGE_ASSIGN_OR_RETURN(
      Statement * insert,
      db_->Cached("INSERT INTO tiles(map_id, layer, lod, ix, iy, iz, part, valid_from, codec, "
                  "codec_version, point_count, content_hash, payload_bytes, payload) "
                  "VALUES (?,?,?,?,?,?, ?,?,?,?,?,?,?,?)"));
  const int64_t hash = HashToSql(TileContentHash(tile.parts));
  for (size_t i = 0; i < tile.parts.size(); ++i) {
    const TilePart& part = tile.parts[i];
    ScopedReset reset(insert);
    STORAGE_RETURN_IF_ERROR(BindKey(insert, 1, map_id, tile.key));
    STORAGE_RETURN_IF_ERROR(insert->Bind(7, i));
    STORAGE_RETURN_IF_ERROR(insert->Bind(8, version));
    STORAGE_RETURN_IF_ERROR(insert->Bind(9, part.codec));
    STORAGE_RETURN_IF_ERROR(insert->Bind(10, part.codec_version));
    STORAGE_RETURN_IF_ERROR(insert->Bind(11, part.point_count));
    STORAGE_RETURN_IF_ERROR(insert->Bind(12, hash));
    STORAGE_RETURN_IF_ERROR(insert->Bind(13, part.payload.size()));
    STORAGE_RETURN_IF_ERROR(insert->Bind(14, Blob{part.payload}));
    STORAGE_RETURN_IF_ERROR(Annotate(
        insert->Run(), absl::StrCat("writing part ", i, " of tile ", tile.key.ToString())));
  }
  return absl::OkStatus();
}

absl::Status SqliteMapStore::Impl::UpsertRegistrationLocked(int64_t map_id,
                                                            const ScanRegistration& registration,
                                                            core::Version version, int64_t now_ns) {
  STORAGE_ASSIGN_OR_RETURN(
      Statement * upsert,
      db_->Cached(
          "INSERT INTO scan_registrations(scan_id, map_id, status, reason, "
          "guess_tx, guess_ty, guess_tz, guess_qx, guess_qy, guess_qz, guess_qw, "
          "corr_tx, corr_ty, corr_tz, corr_qx, corr_qy, corr_qz, corr_qw, "
          "fitness, iterations, version, registered_ns) "
          "VALUES (?,?,?,?, ?,?,?,?,?,?,?, ?,?,?,?,?,?,?, ?,?,?,?) "
          "ON CONFLICT(scan_id) DO UPDATE SET map_id = excluded.map_id, "
          "status = excluded.status, reason = excluded.reason, "
          "guess_tx = excluded.guess_tx, guess_ty = excluded.guess_ty, "
          "guess_tz = excluded.guess_tz, guess_qx = excluded.guess_qx, "
          "guess_qy = excluded.guess_qy, guess_qz = excluded.guess_qz, "
          "guess_qw = excluded.guess_qw, corr_tx = excluded.corr_tx, corr_ty = excluded.corr_ty, "
          "corr_tz = excluded.corr_tz, corr_qx = excluded.corr_qx, corr_qy = excluded.corr_qy, "
          "corr_qz = excluded.corr_qz, corr_qw = excluded.corr_qw, fitness = excluded.fitness, "
          "iterations = excluded.iterations, version = excluded.version, "
          "registered_ns = excluded.registered_ns"));
  ScopedReset reset(upsert);
  STORAGE_RETURN_IF_ERROR(upsert->BindAll(registration.scan_id, map_id,
                                          RegistrationStatusName(registration.status),
                                          registration.reason));
  STORAGE_RETURN_IF_ERROR(BindPose(upsert, 5, registration.guess));
  STORAGE_RETURN_IF_ERROR(BindPose(upsert, 12, registration.corrected));
  STORAGE_RETURN_IF_ERROR(upsert->Bind(19, registration.fitness));
  STORAGE_RETURN_IF_ERROR(upsert->Bind(20, registration.iterations));
  STORAGE_RETURN_IF_ERROR(upsert->Bind(21, version));
  STORAGE_RETURN_IF_ERROR(
      upsert->Bind(22, registration.registered_ns != 0 ? registration.registered_ns : now_ns));
  return Annotate(upsert->Run(),
                  absl::StrCat("recording the registration of scan ", registration.scan_id,
                               " (it must be a scan of this map)"));
}

absl::StatusOr<core::Version> SqliteMapStore::Impl::LatestVersion(const std::string& map_name) {
  absl::MutexLock lock(&mu_);
  STORAGE_ASSIGN_OR_RETURN(Transaction txn,
                           Transaction::Begin(db_.get(), Transaction::Mode::kDeferred));
  STORAGE_ASSIGN_OR_RETURN(const MapRecord map, GetMapLocked(map_name));
  STORAGE_ASSIGN_OR_RETURN(const VersionBounds bounds, VersionBoundsLocked(map.id));
  return bounds.latest;
}

absl::StatusOr<core::Version> SqliteMapStore::Impl::OldestVersion(const std::string& map_name) {
  absl::MutexLock lock(&mu_);
  STORAGE_ASSIGN_OR_RETURN(Transaction txn,
                           Transaction::Begin(db_.get(), Transaction::Mode::kDeferred));
  STORAGE_ASSIGN_OR_RETURN(const MapRecord map, GetMapLocked(map_name));
  STORAGE_ASSIGN_OR_RETURN(const VersionBounds bounds, VersionBoundsLocked(map.id));
  return bounds.oldest;
}

absl::StatusOr<std::vector<VersionRecord>> SqliteMapStore::Impl::ListVersions(
    const std::string& map_name) {
  return ListVersionsAfter(map_name, -1, static_cast<size_t>(INT64_MAX));
}

absl::StatusOr<std::vector<VersionRecord>> SqliteMapStore::Impl::ListVersionsAfter(
    const std::string& map_name, core::Version after, size_t max_count) {
  absl::MutexLock lock(&mu_);
  STORAGE_ASSIGN_OR_RETURN(Transaction txn,
                           Transaction::Begin(db_.get(), Transaction::Mode::kDeferred));
  STORAGE_ASSIGN_OR_RETURN(const MapRecord map, GetMapLocked(map_name));
  STORAGE_ASSIGN_OR_RETURN(
      Statement * list,
      db_->Cached("SELECT version, cause, created_ns, scan_id, tiles_put, tiles_removed "
                  "FROM map_versions WHERE map_id = ? AND version > ? ORDER BY version LIMIT ?"));
  ScopedReset reset(list);
  STORAGE_RETURN_IF_ERROR(
      list->BindAll(map.id, after, static_cast<int64_t>(std::min<size_t>(max_count, INT64_MAX))));
  std::vector<VersionRecord> versions;
  while (true) {
    STORAGE_ASSIGN_OR_RETURN(const bool row, list->Step());
    if (!row) break;
    VersionRecord record;
    record.version = list->ColumnInt64(0);
    record.cause = list->ColumnText(1);
    record.created_ns = list->ColumnInt64(2);
    record.scan_id = list->ColumnInt64(3);  // NULL reads as 0
    record.tiles_put = static_cast<uint64_t>(list->ColumnInt64(4));
    record.tiles_removed = static_cast<uint64_t>(list->ColumnInt64(5));
    versions.push_back(std::move(record));
  }
  return versions;
}

// ---------------------------------------------------------------------------------------------
// Tiles

absl::StatusOr<std::vector<TileInfo>> SqliteMapStore::Impl::ListTiles(
    const std::string& map_name, core::Layer layer, int lod, core::Version version,
    const std::optional<TileBox>& box) {
  core::TileKey probe;
  probe.layer = layer;
  probe.lod = lod;
  STORAGE_RETURN_IF_ERROR(ValidateKey(probe));  // before the map: as INVALID_ARGUMENT first
  return InRead(map_name, [&](const MapRecord& map, const VersionBounds& bounds) {
    return ListTilesIn(map, bounds, layer, lod, version, box);
  });
}

absl::StatusOr<TileData> SqliteMapStore::Impl::GetTile(const std::string& map_name,
                                                       const core::TileKey& key,
                                                       core::Version version) {
  STORAGE_RETURN_IF_ERROR(ValidateKey(key));
  return InRead(map_name, [&](const MapRecord& map, const VersionBounds& bounds) {
    return GetTileIn(map, bounds, key, version);
  });
}

absl::StatusOr<std::vector<std::optional<TileInfo>>> SqliteMapStore::Impl::GetTileInfos(
    const std::string& map_name, const std::vector<core::TileKey>& keys, core::Version version) {
  for (const core::TileKey& key : keys) STORAGE_RETURN_IF_ERROR(ValidateKey(key));
  return InRead(map_name, [&](const MapRecord& map, const VersionBounds& bounds) {
    return GetTileInfosIn(map, bounds, keys, version);
  });
}

// ---------------------------------------------------------------------------------------------
// Read snapshots

absl::Status SqliteMapStore::Impl::BeginRead(const std::string& map_name,
                                             std::unique_ptr<Transaction>* txn, MapRecord* map,
                                             VersionBounds* bounds) {
  mu_.Lock();
  absl::Status status = [&]() -> absl::Status {
    STORAGE_ASSIGN_OR_RETURN(Transaction begun,
                             Transaction::Begin(db_.get(), Transaction::Mode::kDeferred));
    // The snapshot starts at the first read (BEGIN is deferred): the map row.
    STORAGE_ASSIGN_OR_RETURN(*map, GetMapLocked(map_name));
    STORAGE_ASSIGN_OR_RETURN(*bounds, VersionBoundsLocked(map->id));
    *txn = std::make_unique<Transaction>(std::move(begun));
    return absl::OkStatus();
  }();
  if (!status.ok()) mu_.Unlock();  // the transaction (if begun) rolled back already
  return status;
}

void SqliteMapStore::Impl::EndRead(std::unique_ptr<Transaction> txn) {
  mu_.AssertHeld();
  txn.reset();  // a read transaction: nothing to commit, the rollback ends the snapshot
  mu_.Unlock();
}

absl::StatusOr<std::vector<TileInfo>> SqliteMapStore::Impl::ListTilesIn(
    const MapRecord& map, const VersionBounds& bounds, core::Layer layer, int lod,
    core::Version version, const std::optional<TileBox>& box) {
  mu_.AssertHeld();
  core::TileKey probe;
  probe.layer = layer;
  probe.lod = lod;
  STORAGE_RETURN_IF_ERROR(ValidateKey(probe));
  STORAGE_ASSIGN_OR_RETURN(const core::Version at, ResolveVersion(map.name, version, bounds));
  // At the latest version the current rows are exactly the visible ones (partial index).
  const bool latest = at == bounds.latest;
  STORAGE_ASSIGN_OR_RETURN(
      Statement * list,
      db_->Cached(absl::StrCat(
          "SELECT ix, iy, iz, COUNT(*), SUM(payload_bytes), SUM(point_count), MIN(content_hash), "
          "MIN(valid_from) FROM tiles WHERE map_id = ?1 AND layer = ?2 AND lod = ?3 AND ",
          latest ? "valid_to IS NULL"
                 : "valid_from <= ?10 AND (valid_to IS NULL OR valid_to > ?10)",
          " AND ix BETWEEN ?4 AND ?5 AND iy BETWEEN ?6 AND ?7 AND iz BETWEEN ?8 AND ?9 "
          "GROUP BY ix, iy, iz ORDER BY ix, iy, iz")));
  ScopedReset reset(list);
  const TileBox range = box.value_or(TileBox{});
  STORAGE_RETURN_IF_ERROR(list->BindAll(map.id, static_cast<int64_t>(layer), lod, range.min_ix,
                                        range.max_ix, range.min_iy, range.max_iy, range.min_iz,
                                        range.max_iz));
  if (!latest) STORAGE_RETURN_IF_ERROR(list->Bind(10, at));
  std::vector<TileInfo> tiles;
  while (true) {
    STORAGE_ASSIGN_OR_RETURN(const bool row, list->Step());
    if (!row) break;
    TileInfo info;
    info.key = probe;
    info.key.ix = static_cast<int32_t>(list->ColumnInt64(0));
    info.key.iy = static_cast<int32_t>(list->ColumnInt64(1));
    info.key.iz = static_cast<int32_t>(list->ColumnInt64(2));
    info.part_count = static_cast<uint32_t>(list->ColumnInt64(3));
    info.payload_bytes = static_cast<uint64_t>(list->ColumnInt64(4));
    info.point_count = static_cast<uint64_t>(list->ColumnInt64(5));
    info.content_hash = HashFromSql(list->ColumnInt64(6));
    info.written_in = list->ColumnInt64(7);
    tiles.push_back(info);
  }
  return tiles;
}

absl::StatusOr<TileData> SqliteMapStore::Impl::GetTileIn(const MapRecord& map,
                                                         const VersionBounds& bounds,
                                                         const core::TileKey& key,
                                                         core::Version version) {
  mu_.AssertHeld();
  STORAGE_RETURN_IF_ERROR(ValidateKey(key));
  STORAGE_ASSIGN_OR_RETURN(const core::Version at, ResolveVersion(map.name, version, bounds));
  const bool latest = at == bounds.latest;
  static const std::string kAtLatest =
      absl::StrCat("SELECT ", kPartColumns, KeyRowsAt(true), " ORDER BY part");
  static const std::string kAtVersion =
      absl::StrCat("SELECT ", kPartColumns, KeyRowsAt(false), " ORDER BY part");
  STORAGE_ASSIGN_OR_RETURN(Statement * get, db_->Cached(latest ? kAtLatest : kAtVersion));
  ScopedReset reset(get);
  STORAGE_RETURN_IF_ERROR(BindKey(get, 1, map.id, key));
  if (!latest) STORAGE_RETURN_IF_ERROR(get->Bind(7, at));
  TileAssembler tile(key);
  while (true) {
    STORAGE_ASSIGN_OR_RETURN(const bool row, get->Step());
    if (!row) break;
    AddPartRow(*get, 0, &tile);
  }
  if (tile.empty()) return internal::TileNotFound(map, key, at);
  return std::move(tile).Finish();
}

absl::StatusOr<std::vector<std::optional<TileInfo>>> SqliteMapStore::Impl::GetTileInfosIn(
    const MapRecord& map, const VersionBounds& bounds, const std::vector<core::TileKey>& keys,
    core::Version version) {
  mu_.AssertHeld();
  for (const core::TileKey& key : keys) STORAGE_RETURN_IF_ERROR(ValidateKey(key));
  STORAGE_ASSIGN_OR_RETURN(const core::Version at, ResolveVersion(map.name, version, bounds));
  const bool latest = at == bounds.latest;
  constexpr absl::string_view kSums =
      "SELECT COUNT(*), SUM(payload_bytes), SUM(point_count), MIN(content_hash), MIN(valid_from)";
  static const std::string kAtLatest = absl::StrCat(kSums, KeyRowsAt(true));
  static const std::string kAtVersion = absl::StrCat(kSums, KeyRowsAt(false));
  STORAGE_ASSIGN_OR_RETURN(Statement * get, db_->Cached(latest ? kAtLatest : kAtVersion));
  std::vector<std::optional<TileInfo>> infos;
  infos.reserve(keys.size());
  for (const core::TileKey& key : keys) {
    ScopedReset reset(get);
    STORAGE_RETURN_IF_ERROR(BindKey(get, 1, map.id, key));
    if (!latest) STORAGE_RETURN_IF_ERROR(get->Bind(7, at));
    STORAGE_ASSIGN_OR_RETURN(const bool row, get->Step());
    if (!row || get->ColumnInt64(0) == 0) {
      infos.emplace_back();
      continue;
    }
    TileInfo info;
    info.key = key;
    info.part_count = static_cast<uint32_t>(get->ColumnInt64(0));
    info.payload_bytes = static_cast<uint64_t>(get->ColumnInt64(1));
    info.point_count = static_cast<uint64_t>(get->ColumnInt64(2));
    info.content_hash = HashFromSql(get->ColumnInt64(3));
    info.written_in = get->ColumnInt64(4);
    infos.push_back(info);
  }
  return infos;
}

absl::StatusOr<VersionRange> SqliteMapStore::Impl::GetVersionRange(const std::string& map_name) {
  STORAGE_ASSIGN_OR_RETURN(auto map_and_range, GetMapAndVersions(map_name));
  return map_and_range.second;
}

absl::StatusOr<std::pair<MapRecord, VersionRange>> SqliteMapStore::Impl::GetMapAndVersions(
    const std::string& map_name) {
  absl::MutexLock lock(&mu_);
  STORAGE_ASSIGN_OR_RETURN(Transaction txn,
                           Transaction::Begin(db_.get(), Transaction::Mode::kDeferred));
  STORAGE_ASSIGN_OR_RETURN(MapRecord map, GetMapLocked(map_name));
  STORAGE_ASSIGN_OR_RETURN(const VersionBounds bounds, VersionBoundsLocked(map.id));
  return std::make_pair(std::move(map), VersionRange{bounds.oldest, bounds.latest});
}

absl::StatusOr<std::vector<core::TileKey>> SqliteMapStore::Impl::ListChangedTiles(
    const std::string& map_name, core::Version version) {
  absl::MutexLock lock(&mu_);
  STORAGE_ASSIGN_OR_RETURN(Transaction txn,
                           Transaction::Begin(db_.get(), Transaction::Mode::kDeferred));
  STORAGE_ASSIGN_OR_RETURN(const MapRecord map, GetMapLocked(map_name));
  STORAGE_ASSIGN_OR_RETURN(const core::Version at, VersionAtLocked(map, version));
  STORAGE_ASSIGN_OR_RETURN(
      Statement * list,
      db_->Cached("SELECT layer, lod, ix, iy, iz FROM tiles INDEXED BY tiles_by_valid_from "
                  "WHERE map_id = ?1 AND valid_from = ?2 UNION "
                  "SELECT layer, lod, ix, iy, iz FROM tiles INDEXED BY tiles_closed "
                  "WHERE map_id = ?1 AND valid_to = ?2 ORDER BY 1, 2, 3, 4, 5"));
  ScopedReset reset(list);
  STORAGE_RETURN_IF_ERROR(list->BindAll(map.id, at));
  std::vector<core::TileKey> keys;
  while (true) {
    STORAGE_ASSIGN_OR_RETURN(const bool row, list->Step());
    if (!row) break;
    core::TileKey key;
    key.layer = static_cast<core::Layer>(list->ColumnInt64(0));
    key.lod = static_cast<int>(list->ColumnInt64(1));
    key.ix = static_cast<int32_t>(list->ColumnInt64(2));
    key.iy = static_cast<int32_t>(list->ColumnInt64(3));
    key.iz = static_cast<int32_t>(list->ColumnInt64(4));
    keys.push_back(key);
  }
  return keys;
}

absl::StatusOr<core::Version> SqliteMapStore::Impl::ForEachCurrentTile(
    const std::string& map_name, core::Layer layer, int lod,
    const std::function<absl::Status(const TileData&)>& visit) {
  core::TileKey key;
  key.layer = layer;
  key.lod = lod;
  STORAGE_RETURN_IF_ERROR(ValidateKey(key));
  absl::MutexLock lock(&mu_);
  STORAGE_ASSIGN_OR_RETURN(Transaction txn,
                           Transaction::Begin(db_.get(), Transaction::Mode::kDeferred));
  STORAGE_ASSIGN_OR_RETURN(const MapRecord map, GetMapLocked(map_name));
  STORAGE_ASSIGN_OR_RETURN(const VersionBounds bounds, VersionBoundsLocked(map.id));
  STORAGE_ASSIGN_OR_RETURN(
      Statement * list,
      db_->Cached(absl::StrCat("SELECT ix, iy, iz, ", kPartColumns,
                               " FROM tiles WHERE map_id = ? AND layer = ? AND lod = ? AND "
                               "valid_to IS NULL ORDER BY ix, iy, iz, part")));
  ScopedReset reset(list);
  STORAGE_RETURN_IF_ERROR(list->BindAll(map.id, static_cast<int64_t>(layer), lod));
  std::optional<TileAssembler> tile;
  auto flush = [&]() -> absl::Status {
    if (!tile.has_value()) return absl::OkStatus();
    STORAGE_ASSIGN_OR_RETURN(const TileData data, std::move(*tile).Finish());
    tile.reset();
    return visit(data);
  };
  while (true) {
    STORAGE_ASSIGN_OR_RETURN(const bool row, list->Step());
    if (!row) break;
    key.ix = static_cast<int32_t>(list->ColumnInt64(0));
    key.iy = static_cast<int32_t>(list->ColumnInt64(1));
    key.iz = static_cast<int32_t>(list->ColumnInt64(2));
    if (tile.has_value() && tile->key() != key) STORAGE_RETURN_IF_ERROR(flush());
    if (!tile.has_value()) tile.emplace(key);
    AddPartRow(*list, 3, &*tile);
  }
  STORAGE_RETURN_IF_ERROR(flush());
  return bounds.latest;
}

// ---------------------------------------------------------------------------------------------
// History

absl::StatusOr<CompactionResult> SqliteMapStore::Impl::CompactHistory(
    const std::string& map_name, core::Version keep_from_version) {
  if (keep_from_version < 0) {
    return absl::InvalidArgumentError(
        absl::StrCat("keep_from_version ", keep_from_version, " is negative"));
  }
  absl::MutexLock lock(&mu_);
  STORAGE_ASSIGN_OR_RETURN(Transaction txn,
                           Transaction::Begin(db_.get(), Transaction::Mode::kImmediate));
  STORAGE_ASSIGN_OR_RETURN(const MapRecord map, GetMapLocked(map_name));
  STORAGE_ASSIGN_OR_RETURN(const VersionBounds bounds, VersionBoundsLocked(map.id));
  STORAGE_ASSIGN_OR_RETURN(const CompactionResult result,
                           CompactLocked(map, keep_from_version, bounds));
  STORAGE_RETURN_IF_ERROR(txn.Commit());
  return result;
}

absl::StatusOr<CompactionResult> SqliteMapStore::Impl::CompactLocked(const MapRecord& map,
                                                                     core::Version keep_from,
                                                                     const VersionBounds& bounds) {
  CompactionResult result;
  result.oldest_version = bounds.oldest;
  if (keep_from <= bounds.oldest) return result;
  STORAGE_RETURN_IF_ERROR(internal::CheckCompactionTarget(map, keep_from, bounds));
  {
    STORAGE_ASSIGN_OR_RETURN(
        Statement * drop,
        db_->Cached("DELETE FROM tiles WHERE map_id = ? AND valid_to IS NOT NULL AND "
                    "valid_to <= ?"));
    ScopedReset reset(drop);
    STORAGE_RETURN_IF_ERROR(drop->BindAll(map.id, keep_from));
    STORAGE_RETURN_IF_ERROR(drop->Run());
    result.tile_rows_deleted = static_cast<uint64_t>(db_->Changes());
  }
  {
    STORAGE_ASSIGN_OR_RETURN(
        Statement * drop, db_->Cached("DELETE FROM map_versions WHERE map_id = ? AND version < ?"));
    ScopedReset reset(drop);
    STORAGE_RETURN_IF_ERROR(drop->BindAll(map.id, keep_from));
    STORAGE_RETURN_IF_ERROR(drop->Run());
    result.versions_deleted = static_cast<uint64_t>(db_->Changes());
  }
  STORAGE_ASSIGN_OR_RETURN(Statement * mark,
                           db_->Cached("UPDATE maps SET oldest_version = ? WHERE id = ?"));
  ScopedReset reset(mark);
  STORAGE_RETURN_IF_ERROR(mark->BindAll(keep_from, map.id));
  STORAGE_RETURN_IF_ERROR(mark->Run());
  result.oldest_version = keep_from;
  return result;
}

// ---------------------------------------------------------------------------------------------
// Registrations

absl::StatusOr<std::vector<RegistrationRecord>> SqliteMapStore::Impl::GetRegistrations(
    const std::string& map_name, const std::string& session_name, core::Version version) {
  absl::MutexLock lock(&mu_);
  STORAGE_ASSIGN_OR_RETURN(Transaction txn,
                           Transaction::Begin(db_.get(), Transaction::Mode::kDeferred));
  STORAGE_ASSIGN_OR_RETURN(const MapRecord map, GetMapLocked(map_name));
  int64_t session_id = 0;
  if (!session_name.empty()) {
    STORAGE_ASSIGN_OR_RETURN(session_id, SessionIdLocked(map, session_name));
  }
  STORAGE_ASSIGN_OR_RETURN(const core::Version at, VersionAtLocked(map, version));
  STORAGE_ASSIGN_OR_RETURN(
      Statement * list,
      db_->Cached(absl::StrCat(
          "SELECT g.scan_id, s.name, r.name, sc.seq, sc.stamp_ns, g.status, g.reason, "
          "g.guess_tx, g.guess_ty, g.guess_tz, g.guess_qx, g.guess_qy, g.guess_qz, g.guess_qw, "
          "g.corr_tx, g.corr_ty, g.corr_tz, g.corr_qx, g.corr_qy, g.corr_qz, g.corr_qw, "
          "g.fitness, g.iterations, g.version, g.registered_ns FROM scan_registrations g "
          "JOIN scans sc ON sc.id = g.scan_id JOIN sessions s ON s.id = sc.session_id "
          "JOIN robots r ON r.id = s.robot_id "
          "WHERE g.map_id = ?1 AND g.version <= ?2 AND g.status != 'pending'",
          session_name.empty() ? "" : " AND sc.session_id = ?3", " ORDER BY s.name, sc.seq")));
  ScopedReset reset(list);
  STORAGE_RETURN_IF_ERROR(list->BindAll(map.id, at));
  if (!session_name.empty()) STORAGE_RETURN_IF_ERROR(list->Bind(3, session_id));
  std::vector<RegistrationRecord> records;
  while (true) {
    STORAGE_ASSIGN_OR_RETURN(const bool row, list->Step());
    if (!row) break;
    RegistrationRecord record;
    record.scan_id = list->ColumnInt64(0);
    record.session_name = list->ColumnText(1);
    record.robot_name = list->ColumnText(2);
    record.seq = static_cast<uint64_t>(list->ColumnInt64(3));
    record.stamp_ns = list->ColumnInt64(4);
    if (!internal::ParseRegistrationStatus(list->ColumnText(5), &record.status)) {
      return absl::DataLossError(absl::StrCat("scan ", record.scan_id, " has an unknown status '",
                                              list->ColumnText(5), "'"));
    }
    record.reason = list->ColumnText(6);
    record.guess = PoseFromColumns(*list, 7);
    record.corrected = PoseFromColumns(*list, 14);
    record.fitness = list->ColumnDouble(21);
    record.iterations = static_cast<int>(list->ColumnInt64(22));
    record.version = list->ColumnInt64(23);
    record.registered_ns = list->ColumnInt64(24);
    records.push_back(std::move(record));
  }
  return records;
}

absl::StatusOr<RegistrationCounts> SqliteMapStore::Impl::RegistrationCountsLocked(int64_t map_id) {
  STORAGE_ASSIGN_OR_RETURN(
      Statement * count,
      db_->Cached("SELECT (SELECT COUNT(*) FROM scans WHERE map_id = ?1), "
                  "(SELECT COUNT(*) FROM scan_registrations WHERE map_id = ?1 AND "
                  "status = 'registered'), "
                  "(SELECT COUNT(*) FROM scan_registrations WHERE map_id = ?1 AND "
                  "status = 'unregistered')"));
  ScopedReset reset(count);
  STORAGE_RETURN_IF_ERROR(count->BindAll(map_id));
  STORAGE_ASSIGN_OR_RETURN(const bool row, count->Step());
  if (!row) return absl::InternalError("no row from the registration count query");
  RegistrationCounts counts;
  const auto scans = static_cast<uint64_t>(count->ColumnInt64(0));
  counts.registered = static_cast<uint64_t>(count->ColumnInt64(1));
  counts.unregistered = static_cast<uint64_t>(count->ColumnInt64(2));
  counts.pending = scans - counts.registered - counts.unregistered;
  return counts;
}

absl::StatusOr<RegistrationCounts> SqliteMapStore::Impl::GetRegistrationCounts(
    const std::string& map_name) {
  absl::MutexLock lock(&mu_);
  STORAGE_ASSIGN_OR_RETURN(Transaction txn,
                           Transaction::Begin(db_.get(), Transaction::Mode::kDeferred));
  STORAGE_ASSIGN_OR_RETURN(const MapRecord map, GetMapLocked(map_name));
  return RegistrationCountsLocked(map.id);
}

absl::StatusOr<std::vector<int64_t>> SqliteMapStore::Impl::ListScansWithoutRegistration(
    const std::string& map_name) {
  absl::MutexLock lock(&mu_);
  STORAGE_ASSIGN_OR_RETURN(Transaction txn,
                           Transaction::Begin(db_.get(), Transaction::Mode::kDeferred));
  STORAGE_ASSIGN_OR_RETURN(const MapRecord map, GetMapLocked(map_name));
  STORAGE_ASSIGN_OR_RETURN(
      Statement * list,
      db_->Cached("SELECT sc.id FROM scans sc WHERE sc.map_id = ? AND NOT EXISTS (SELECT 1 FROM "
                  "scan_registrations g WHERE g.scan_id = sc.id AND g.status != 'pending') "
                  "ORDER BY sc.id"));
  ScopedReset reset(list);
  STORAGE_RETURN_IF_ERROR(list->BindAll(map.id));
  std::vector<int64_t> ids;
  while (true) {
    STORAGE_ASSIGN_OR_RETURN(const bool row, list->Step());
    if (!row) break;
    ids.push_back(list->ColumnInt64(0));
  }
  return ids;
}

// ---------------------------------------------------------------------------------------------
// MapStore forwarding

absl::StatusOr<core::Version> SqliteMapStore::CommitVersion(const VersionCommit& commit) {
  return impl_->CommitVersion(commit);
}
absl::StatusOr<core::Version> SqliteMapStore::LatestVersion(const std::string& map_name) {
  return impl_->LatestVersion(map_name);
}
absl::StatusOr<core::Version> SqliteMapStore::OldestVersion(const std::string& map_name) {
  return impl_->OldestVersion(map_name);
}
absl::StatusOr<std::vector<VersionRecord>> SqliteMapStore::ListVersions(
    const std::string& map_name) {
  return impl_->ListVersions(map_name);
}
absl::StatusOr<std::vector<VersionRecord>> SqliteMapStore::ListVersionsAfter(
    const std::string& map_name, core::Version after, size_t max_count) {
  return impl_->ListVersionsAfter(map_name, after, max_count);
}
absl::StatusOr<std::vector<TileInfo>> SqliteMapStore::ListTiles(const std::string& map_name,
                                                                core::Layer layer, int lod,
                                                                core::Version version,
                                                                const std::optional<TileBox>& box) {
  return impl_->ListTiles(map_name, layer, lod, version, box);
}
absl::StatusOr<TileData> SqliteMapStore::GetTile(const std::string& map_name,
                                                 const core::TileKey& key, core::Version version) {
  return impl_->GetTile(map_name, key, version);
}
absl::StatusOr<std::vector<std::optional<TileInfo>>> SqliteMapStore::GetTileInfos(
    const std::string& map_name, const std::vector<core::TileKey>& keys, core::Version version) {
  return impl_->GetTileInfos(map_name, keys, version);
}
absl::StatusOr<VersionRange> SqliteMapStore::GetVersionRange(const std::string& map_name) {
  return impl_->GetVersionRange(map_name);
}
absl::StatusOr<std::unique_ptr<MapStore::ReadSnapshot>> SqliteMapStore::BeginRead(
    const std::string& map_name) {
  std::unique_ptr<Transaction> txn;
  MapRecord map;
  VersionBounds bounds;
  STORAGE_RETURN_IF_ERROR(impl_->BeginRead(map_name, &txn, &map, &bounds));
  return std::unique_ptr<ReadSnapshot>(new Snapshot(impl_.get(), std::move(txn), std::move(map),
                                                    VersionRange{bounds.oldest, bounds.latest}));
}

SqliteMapStore::Snapshot::Snapshot(Impl* impl, std::unique_ptr<Transaction> txn, MapRecord map,
                                   VersionRange versions)
    : ReadSnapshot(std::move(map), versions), impl_(impl), txn_(std::move(txn)) {}

SqliteMapStore::Snapshot::~Snapshot() { impl_->EndRead(std::move(txn_)); }

absl::StatusOr<std::vector<TileInfo>> SqliteMapStore::Snapshot::ListTiles(
    core::Layer layer, int lod, core::Version version, const std::optional<TileBox>& box) {
  return impl_->ListTilesIn(map(), {versions().oldest, versions().latest}, layer, lod, version,
                            box);
}

absl::StatusOr<std::vector<std::optional<TileInfo>>> SqliteMapStore::Snapshot::GetTileInfos(
    const std::vector<core::TileKey>& keys, core::Version version) {
  return impl_->GetTileInfosIn(map(), {versions().oldest, versions().latest}, keys, version);
}

absl::StatusOr<TileData> SqliteMapStore::Snapshot::GetTile(const core::TileKey& key,
                                                           core::Version version) {
  return impl_->GetTileIn(map(), {versions().oldest, versions().latest}, key, version);
}

absl::StatusOr<std::pair<MapRecord, VersionRange>> SqliteMapStore::GetMapAndVersions(
    const std::string& map_name) {
  return impl_->GetMapAndVersions(map_name);
}
absl::StatusOr<std::vector<core::TileKey>> SqliteMapStore::ListChangedTiles(
    const std::string& map_name, core::Version version) {
  return impl_->ListChangedTiles(map_name, version);
}
absl::StatusOr<std::vector<RegistrationRecord>> SqliteMapStore::GetRegistrations(
    const std::string& map_name, const std::string& session_name, core::Version version) {
  return impl_->GetRegistrations(map_name, session_name, version);
}
absl::StatusOr<RegistrationCounts> SqliteMapStore::GetRegistrationCounts(
    const std::string& map_name) {
  return impl_->GetRegistrationCounts(map_name);
}
absl::StatusOr<CompactionResult> SqliteMapStore::CompactHistory(const std::string& map_name,
                                                                core::Version keep_from_version) {
  return impl_->CompactHistory(map_name, keep_from_version);
}
absl::StatusOr<core::Version> SqliteMapStore::ForEachCurrentTile(
    const std::string& map_name, core::Layer layer, int lod,
    const std::function<absl::Status(const TileData&)>& visit) {
  return impl_->ForEachCurrentTile(map_name, layer, lod, visit);
}
absl::StatusOr<std::vector<TileData>> SqliteMapStore::ListCurrentTiles(const std::string& map_name,
                                                                       core::Layer layer, int lod) {
  std::vector<TileData> tiles;
  STORAGE_RETURN_IF_ERROR(ForEachCurrentTile(map_name, layer, lod, [&tiles](const TileData& tile) {
                            tiles.push_back(tile);
                            return absl::OkStatus();
                          }).status());
  return tiles;
}
absl::StatusOr<std::vector<int64_t>> SqliteMapStore::ListScansWithoutRegistration(
    const std::string& map_name) {
  return impl_->ListScansWithoutRegistration(map_name);
}

}  // namespace hybridmap::storage
