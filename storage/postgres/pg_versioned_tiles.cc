// PostgresMapStore: map versions, copy-on-write tiles, read snapshots, registration results and
// history compaction (the semantics of storage/sqlite/versioned_tiles.cc).
#include <algorithm>
#include <string>
#include <utility>
#include <vector>

#include "absl/strings/str_cat.h"
#include "storage/postgres/pg.h"
#include "storage/postgres/postgres_map_store.h"
#include "storage/postgres/postgres_map_store_impl.h"
#include "storage/status_macros.h"

namespace hybridmap::storage {
namespace {

using internal::HashFromSql;
using internal::HashToSql;
using internal::kPartColumns;
using internal::NowNs;
using internal::ResolveVersion;
using internal::TileAssembler;
using internal::ValidateKey;
using internal::VersionBounds;
using pg_internal::PoseFromColumns;

void AddKey(pg::Params* params, int64_t map_id, const core::TileKey& key) {
  params->Int64(map_id).Int64(static_cast<int64_t>(key.layer)).Int64(key.lod);
  params->Int64(key.ix).Int64(key.iy).Int64(key.iz);
}

constexpr absl::string_view kKey =
    "map_id = $1 AND layer = $2 AND lod = $3 AND ix = $4 AND iy = $5 AND iz = $6";
// The rows of one key ($1 map, $2..$6 key) visible at the latest version, or at version $7.
std::string KeyRowsAt(bool latest) {
  return latest ? absl::StrCat(" FROM tiles WHERE ", kKey, " AND valid_to IS NULL")
                : absl::StrCat(" FROM tiles WHERE ", kKey,
                               " AND valid_from <= $7 AND (valid_to IS NULL OR valid_to > $7)");
}

// Adds the part row `row` with kPartColumns from column `first` to `tile`.
void AddPartRow(const pg::Result& rows, int row, int first, TileAssembler* tile) {
  TilePart part;
  part.codec = rows.Text(row, first + 2);
  part.codec_version = rows.Text(row, first + 3);
  part.point_count = static_cast<uint32_t>(rows.Int64(row, first + 4));
  part.payload = rows.Text(row, first + 6);
  tile->Add(rows.Int64(row, first), rows.Int64(row, first + 1),
            HashFromSql(rows.Int64(row, first + 5)), std::move(part));
}

// COUNT, sums, hash and written_in of a tile's rows, from column `first`.
void InfoFromRow(const pg::Result& rows, int row, int first, TileInfo* info) {
  info->part_count = static_cast<uint32_t>(rows.Int64(row, first));
  info->payload_bytes = static_cast<uint64_t>(rows.Int64(row, first + 1));
  info->point_count = static_cast<uint64_t>(rows.Int64(row, first + 2));
  info->content_hash = HashFromSql(rows.Int64(row, first + 3));
  info->written_in = rows.Int64(row, first + 4);
}
constexpr absl::string_view kInfoColumns =
    "COUNT(*), SUM(payload_bytes)::bigint, SUM(point_count)::bigint, MIN(content_hash), "
    "MIN(valid_from)";

}  // namespace

// ---------------------------------------------------------------------------------------------
// Versions

absl::StatusOr<VersionBounds> PostgresMapStore::VersionBoundsLocked(int64_t map_id) {
  STORAGE_ASSIGN_OR_RETURN(
      const pg::Result rows,
      db_->Run("SELECT m.oldest_version, COALESCE((SELECT MAX(version) FROM map_versions "
               "WHERE map_id = m.id), m.oldest_version) FROM maps m WHERE m.id = $1",
               pg::Params().Int64(map_id)));
  if (rows.rows() == 0)
    return absl::NotFoundError(absl::StrCat("map id ", map_id, " does not exist"));
  return VersionBounds{rows.Int64(0, 0), rows.Int64(0, 1)};
}

absl::StatusOr<core::Version> PostgresMapStore::VersionAtLocked(const MapRecord& map,
                                                                core::Version version) {
  STORAGE_ASSIGN_OR_RETURN(const VersionBounds bounds, VersionBoundsLocked(map.id));
  return ResolveVersion(map.name, version, bounds);
}

absl::StatusOr<core::Version> PostgresMapStore::CommitVersion(const VersionCommit& commit) {
  STORAGE_RETURN_IF_ERROR(internal::ValidateCommit(commit));
  return InWrite([&] { return CommitLocked(commit); });
}

absl::StatusOr<core::Version> PostgresMapStore::CommitLocked(const VersionCommit& commit) {
  const int64_t now_ns = NowNs();
  // The map row's lock makes this the map's only writer until the transaction ends.
  STORAGE_ASSIGN_OR_RETURN(const MapRecord map, GetMapLocked(commit.map_name, /*lock=*/true));
  STORAGE_ASSIGN_OR_RETURN(const VersionBounds bounds, VersionBoundsLocked(map.id));
  STORAGE_RETURN_IF_ERROR(internal::CheckExpectedLatest(commit, bounds.latest));
  const core::Version version = bounds.latest + 1;
  pg::Params params;
  params.Int64(map.id).Int64(version).Text(commit.cause);
  params.Int64(commit.created_ns != 0 ? commit.created_ns : now_ns);
  if (commit.scan_id != 0) {
    params.Int64(commit.scan_id);
  } else {
    params.NullInt64();
  }
  params.Int64(static_cast<int64_t>(commit.put_tiles.size()));
  params.Int64(static_cast<int64_t>(commit.remove_tiles.size()));
  // A foreign key failure here: commit.scan_id is no scan of this map.
  STORAGE_RETURN_IF_ERROR(
      db_->Run("INSERT INTO map_versions(map_id, version, cause, created_ns, scan_id, tiles_put, "
               "tiles_removed) VALUES ($1,$2,$3,$4,$5,$6,$7)",
               params,
               absl::StrCat("recording version ", version, " of map '", map.name,
                            "' caused by scan ", commit.scan_id))
          .status());
  STORAGE_RETURN_IF_ERROR(WriteTilesLocked(map, commit, version, bounds.latest));
  for (const ScanRegistration& registration : commit.registrations) {
    STORAGE_RETURN_IF_ERROR(UpsertRegistrationLocked(map.id, registration, version, now_ns));
  }
  const int64_t keep = map.settings.history_keep_versions;
  if (keep > 0 && version - keep + 1 > bounds.oldest) {
    STORAGE_RETURN_IF_ERROR(
        CompactLocked(map, version - keep + 1, VersionBounds{bounds.oldest, version}).status());
  }
  if (commit.hybrid_source_version > 0) {  // the hybrid pass's bookkeeping
    STORAGE_RETURN_IF_ERROR(RecordHybridPassLocked(map.id, commit.hybrid_source_version, version,
                                                   commit.hybrid_rebuild_ns, now_ns));
  }
  return version;
}

absl::Status PostgresMapStore::WriteTilesLocked(const MapRecord& map, const VersionCommit& commit,
                                                core::Version version, core::Version latest) {
  for (const core::TileKey& key : commit.remove_tiles) {
    STORAGE_ASSIGN_OR_RETURN(const int64_t closed, CloseTileLocked(map.id, key, version));
    if (closed == 0) return internal::RemovedTileMissing(map, key, latest);
  }
  for (const TileWrite& tile : commit.put_tiles) {
    STORAGE_RETURN_IF_ERROR(CloseTileLocked(map.id, tile.key, version).status());
    STORAGE_RETURN_IF_ERROR(InsertTileLocked(map.id, tile, version));
  }
  return absl::OkStatus();
}

absl::StatusOr<int64_t> PostgresMapStore::CloseTileLocked(int64_t map_id, const core::TileKey& key,
                                                          core::Version version) {
  pg::Params params;
  AddKey(&params, map_id, key);
  params.Int64(version);
  STORAGE_ASSIGN_OR_RETURN(
      const pg::Result closed,
      db_->Run(absl::StrCat("UPDATE tiles SET valid_to = $7 WHERE ", kKey, " AND valid_to IS NULL"),
               params));
  return closed.Affected();
}

absl::Status PostgresMapStore::InsertTileLocked(int64_t map_id, const TileWrite& tile,
                                                core::Version version) {
  const int64_t hash = HashToSql(TileContentHash(tile.parts));
  for (size_t i = 0; i < tile.parts.size(); ++i) {
    const TilePart& part = tile.parts[i];
    pg::Params params;
    AddKey(&params, map_id, tile.key);
    params.Int64(static_cast<int64_t>(i)).Int64(version).Text(part.codec).Text(part.codec_version);
    params.Int64(part.point_count).Int64(hash).Int64(static_cast<int64_t>(part.payload.size()));
    params.Bytes(part.payload);
    STORAGE_RETURN_IF_ERROR(
        db_->Run("INSERT INTO tiles(map_id, layer, lod, ix, iy, iz, part, valid_from, codec, "
                 "codec_version, point_count, content_hash, payload_bytes, payload) "
                 "VALUES ($1,$2,$3,$4,$5,$6,$7,$8,$9,$10,$11,$12,$13,$14)",
                 params, absl::StrCat("writing part ", i, " of tile ", tile.key.ToString()))
            .status());
  }
  return absl::OkStatus();
}

absl::Status PostgresMapStore::UpsertRegistrationLocked(int64_t map_id,
                                                        const ScanRegistration& registration,
                                                        core::Version version, int64_t now_ns) {
  pg::Params params;
  params.Int64(registration.scan_id).Int64(map_id);
  params.Text(RegistrationStatusName(registration.status)).Text(registration.reason);
  pg_internal::AddPose(&params, registration.guess);
  pg_internal::AddPose(&params, registration.corrected);
  params.Double(registration.fitness).Int64(registration.iterations).Int64(version);
  params.Int64(registration.registered_ns != 0 ? registration.registered_ns : now_ns);
  return db_
      ->Run(
          "INSERT INTO scan_registrations(scan_id, map_id, status, reason, "
          "guess_tx, guess_ty, guess_tz, guess_qx, guess_qy, guess_qz, guess_qw, "
          "corr_tx, corr_ty, corr_tz, corr_qx, corr_qy, corr_qz, corr_qw, "
          "fitness, iterations, version, registered_ns) VALUES ($1,$2,$3,$4, "
          "$5,$6,$7,$8,$9,$10,$11, $12,$13,$14,$15,$16,$17,$18, $19,$20,$21,$22) "
          "ON CONFLICT (scan_id) DO UPDATE SET map_id = excluded.map_id, "
          "status = excluded.status, reason = excluded.reason, "
          "guess_tx = excluded.guess_tx, guess_ty = excluded.guess_ty, "
          "guess_tz = excluded.guess_tz, guess_qx = excluded.guess_qx, "
          "guess_qy = excluded.guess_qy, guess_qz = excluded.guess_qz, "
          "guess_qw = excluded.guess_qw, corr_tx = excluded.corr_tx, "
          "corr_ty = excluded.corr_ty, corr_tz = excluded.corr_tz, "
          "corr_qx = excluded.corr_qx, corr_qy = excluded.corr_qy, "
          "corr_qz = excluded.corr_qz, corr_qw = excluded.corr_qw, "
          "fitness = excluded.fitness, iterations = excluded.iterations, "
          "version = excluded.version, registered_ns = excluded.registered_ns",
          params,
          absl::StrCat("recording the registration of scan ", registration.scan_id,
                       " (it must be a scan of this map)"))
      .status();
}

absl::StatusOr<core::Version> PostgresMapStore::LatestVersion(const std::string& map_name) {
  STORAGE_ASSIGN_OR_RETURN(const VersionRange range, GetVersionRange(map_name));
  return range.latest;
}

absl::StatusOr<core::Version> PostgresMapStore::OldestVersion(const std::string& map_name) {
  STORAGE_ASSIGN_OR_RETURN(const VersionRange range, GetVersionRange(map_name));
  return range.oldest;
}

absl::StatusOr<std::vector<VersionRecord>> PostgresMapStore::ListVersions(
    const std::string& map_name) {
  return ListVersionsAfter(map_name, -1, static_cast<size_t>(INT64_MAX));
}

absl::StatusOr<std::vector<VersionRecord>> PostgresMapStore::ListVersionsAfter(
    const std::string& map_name, core::Version after, size_t max_count) {
  return InSnapshot([&]() -> absl::StatusOr<std::vector<VersionRecord>> {
    STORAGE_ASSIGN_OR_RETURN(const MapRecord map, GetMapLocked(map_name));
    STORAGE_ASSIGN_OR_RETURN(
        const pg::Result rows,
        db_->Run("SELECT version, cause, created_ns, scan_id, tiles_put, tiles_removed FROM "
                 "map_versions WHERE map_id = $1 AND version > $2 ORDER BY version LIMIT $3",
                 pg::Params().Int64(map.id).Int64(after).Int64(
                     static_cast<int64_t>(std::min<size_t>(max_count, INT64_MAX)))));
    std::vector<VersionRecord> versions;
    for (int i = 0; i < rows.rows(); ++i) {
      VersionRecord record;
      record.version = rows.Int64(i, 0);
      record.cause = rows.Text(i, 1);
      record.created_ns = rows.Int64(i, 2);
      record.scan_id = rows.Int64(i, 3);  // NULL reads as 0
      record.tiles_put = static_cast<uint64_t>(rows.Int64(i, 4));
      record.tiles_removed = static_cast<uint64_t>(rows.Int64(i, 5));
      versions.push_back(std::move(record));
    }
    return versions;
  });
}

// ---------------------------------------------------------------------------------------------
// Tiles

absl::StatusOr<std::vector<TileInfo>> PostgresMapStore::ListTiles(
    const std::string& map_name, core::Layer layer, int lod, core::Version version,
    const std::optional<TileBox>& box) {
  STORAGE_RETURN_IF_ERROR(internal::ValidateLayerLod(layer, lod));
  return InSnapshot([&]() -> absl::StatusOr<std::vector<TileInfo>> {
    STORAGE_ASSIGN_OR_RETURN(const MapRecord map, GetMapLocked(map_name));
    STORAGE_ASSIGN_OR_RETURN(const VersionBounds bounds, VersionBoundsLocked(map.id));
    return ListTilesIn(map, bounds, layer, lod, version, box);
  });
}

absl::StatusOr<TileData> PostgresMapStore::GetTile(const std::string& map_name,
                                                   const core::TileKey& key,
                                                   core::Version version) {
  STORAGE_RETURN_IF_ERROR(ValidateKey(key));
  return InSnapshot([&]() -> absl::StatusOr<TileData> {
    STORAGE_ASSIGN_OR_RETURN(const MapRecord map, GetMapLocked(map_name));
    STORAGE_ASSIGN_OR_RETURN(const VersionBounds bounds, VersionBoundsLocked(map.id));
    return GetTileIn(map, bounds, key, version);
  });
}

absl::StatusOr<std::vector<std::optional<TileInfo>>> PostgresMapStore::GetTileInfos(
    const std::string& map_name, const std::vector<core::TileKey>& keys, core::Version version) {
  for (const core::TileKey& key : keys) STORAGE_RETURN_IF_ERROR(ValidateKey(key));
  return InSnapshot([&]() -> absl::StatusOr<std::vector<std::optional<TileInfo>>> {
    STORAGE_ASSIGN_OR_RETURN(const MapRecord map, GetMapLocked(map_name));
    STORAGE_ASSIGN_OR_RETURN(const VersionBounds bounds, VersionBoundsLocked(map.id));
    return GetTileInfosIn(map, bounds, keys, version);
  });
}

absl::StatusOr<std::vector<TileInfo>> PostgresMapStore::ListTilesIn(
    const MapRecord& map, const VersionBounds& bounds, core::Layer layer, int lod,
    core::Version version, const std::optional<TileBox>& box) {
  STORAGE_RETURN_IF_ERROR(internal::ValidateLayerLod(layer, lod));
  STORAGE_ASSIGN_OR_RETURN(const core::Version at, ResolveVersion(map.name, version, bounds));
  const bool latest = at == bounds.latest;  // the current rows are exactly the visible ones
  const TileBox range = box.value_or(TileBox{});
  pg::Params params;
  params.Int64(map.id).Int64(static_cast<int64_t>(layer)).Int64(lod);
  params.Int64(range.min_ix).Int64(range.max_ix).Int64(range.min_iy).Int64(range.max_iy);
  params.Int64(range.min_iz).Int64(range.max_iz);
  if (!latest) params.Int64(at);
  STORAGE_ASSIGN_OR_RETURN(
      const pg::Result rows,
      db_->Run(absl::StrCat("SELECT ix, iy, iz, ", kInfoColumns,
                            " FROM tiles WHERE map_id = $1 AND layer = $2 AND lod = $3 AND ",
                            latest ? "valid_to IS NULL"
                                   : "valid_from <= $10 AND (valid_to IS NULL OR valid_to > $10)",
                            " AND ix BETWEEN $4 AND $5 AND iy BETWEEN $6 AND $7 AND iz BETWEEN "
                            "$8 AND $9 GROUP BY ix, iy, iz ORDER BY ix, iy, iz"),
               params));
  std::vector<TileInfo> tiles;
  tiles.reserve(static_cast<size_t>(rows.rows()));
  for (int i = 0; i < rows.rows(); ++i) {
    TileInfo info;
    info.key.layer = layer;
    info.key.lod = lod;
    info.key.ix = static_cast<int32_t>(rows.Int64(i, 0));
    info.key.iy = static_cast<int32_t>(rows.Int64(i, 1));
    info.key.iz = static_cast<int32_t>(rows.Int64(i, 2));
    InfoFromRow(rows, i, 3, &info);
    tiles.push_back(info);
  }
  return tiles;
}

absl::StatusOr<TileData> PostgresMapStore::GetTileIn(const MapRecord& map,
                                                     const VersionBounds& bounds,
                                                     const core::TileKey& key,
                                                     core::Version version) {
  STORAGE_RETURN_IF_ERROR(ValidateKey(key));
  STORAGE_ASSIGN_OR_RETURN(const core::Version at, ResolveVersion(map.name, version, bounds));
  const bool latest = at == bounds.latest;
  static const std::string kAtLatest =
      absl::StrCat("SELECT ", kPartColumns, KeyRowsAt(true), " ORDER BY part");
  static const std::string kAtVersion =
      absl::StrCat("SELECT ", kPartColumns, KeyRowsAt(false), " ORDER BY part");
  pg::Params params;
  AddKey(&params, map.id, key);
  if (!latest) params.Int64(at);
  STORAGE_ASSIGN_OR_RETURN(const pg::Result rows,
                           db_->Run(latest ? kAtLatest : kAtVersion, params));
  TileAssembler tile(key);
  for (int i = 0; i < rows.rows(); ++i) AddPartRow(rows, i, 0, &tile);
  if (tile.empty()) return internal::TileNotFound(map, key, at);
  return std::move(tile).Finish();
}

absl::StatusOr<std::vector<std::optional<TileInfo>>> PostgresMapStore::GetTileInfosIn(
    const MapRecord& map, const VersionBounds& bounds, const std::vector<core::TileKey>& keys,
    core::Version version) {
  for (const core::TileKey& key : keys) STORAGE_RETURN_IF_ERROR(ValidateKey(key));
  STORAGE_ASSIGN_OR_RETURN(const core::Version at, ResolveVersion(map.name, version, bounds));
  const bool latest = at == bounds.latest;
  static const std::string kAtLatest = absl::StrCat("SELECT ", kInfoColumns, KeyRowsAt(true));
  static const std::string kAtVersion = absl::StrCat("SELECT ", kInfoColumns, KeyRowsAt(false));
  std::vector<std::optional<TileInfo>> infos;
  infos.reserve(keys.size());
  for (const core::TileKey& key : keys) {
    pg::Params params;
    AddKey(&params, map.id, key);
    if (!latest) params.Int64(at);
    STORAGE_ASSIGN_OR_RETURN(const pg::Result rows,
                             db_->Run(latest ? kAtLatest : kAtVersion, params));
    if (rows.rows() == 0 || rows.Int64(0, 0) == 0) {
      infos.emplace_back();
      continue;
    }
    TileInfo info;
    info.key = key;
    InfoFromRow(rows, 0, 0, &info);
    infos.push_back(info);
  }
  return infos;
}

absl::StatusOr<VersionRange> PostgresMapStore::GetVersionRange(const std::string& map_name) {
  STORAGE_ASSIGN_OR_RETURN(auto map_and_range, GetMapAndVersions(map_name));
  return map_and_range.second;
}

absl::StatusOr<std::pair<MapRecord, VersionRange>> PostgresMapStore::GetMapAndVersions(
    const std::string& map_name) {
  return InSnapshot([&]() -> absl::StatusOr<std::pair<MapRecord, VersionRange>> {
    STORAGE_ASSIGN_OR_RETURN(MapRecord map, GetMapLocked(map_name));
    STORAGE_ASSIGN_OR_RETURN(const VersionBounds bounds, VersionBoundsLocked(map.id));
    return std::make_pair(std::move(map), VersionRange{bounds.oldest, bounds.latest});
  });
}

absl::StatusOr<std::vector<core::TileKey>> PostgresMapStore::ListChangedTiles(
    const std::string& map_name, core::Version version) {
  return InSnapshot([&]() -> absl::StatusOr<std::vector<core::TileKey>> {
    STORAGE_ASSIGN_OR_RETURN(const MapRecord map, GetMapLocked(map_name));
    STORAGE_ASSIGN_OR_RETURN(const core::Version at, VersionAtLocked(map, version));
    STORAGE_ASSIGN_OR_RETURN(
        const pg::Result rows,
        db_->Run("SELECT layer, lod, ix, iy, iz FROM tiles WHERE map_id = $1 AND valid_from = $2 "
                 "UNION SELECT layer, lod, ix, iy, iz FROM tiles WHERE map_id = $1 AND "
                 "valid_to = $2 ORDER BY 1, 2, 3, 4, 5",
                 pg::Params().Int64(map.id).Int64(at)));
    std::vector<core::TileKey> keys;
    for (int i = 0; i < rows.rows(); ++i) {
      core::TileKey key;
      key.layer = static_cast<core::Layer>(rows.Int64(i, 0));
      key.lod = static_cast<int>(rows.Int64(i, 1));
      key.ix = static_cast<int32_t>(rows.Int64(i, 2));
      key.iy = static_cast<int32_t>(rows.Int64(i, 3));
      key.iz = static_cast<int32_t>(rows.Int64(i, 4));
      keys.push_back(key);
    }
    return keys;
  });
}

absl::StatusOr<core::Version> PostgresMapStore::ForEachCurrentTile(
    const std::string& map_name, core::Layer layer, int lod,
    const std::function<absl::Status(const TileData&)>& visit) {
  STORAGE_RETURN_IF_ERROR(internal::ValidateLayerLod(layer, lod));
  return InSnapshot([&]() -> absl::StatusOr<core::Version> {
    STORAGE_ASSIGN_OR_RETURN(const MapRecord map, GetMapLocked(map_name));
    STORAGE_ASSIGN_OR_RETURN(const VersionBounds bounds, VersionBoundsLocked(map.id));
    STORAGE_ASSIGN_OR_RETURN(
        const pg::Result rows,
        db_->Run(absl::StrCat("SELECT ix, iy, iz, ", kPartColumns,
                              " FROM tiles WHERE map_id = $1 AND layer = $2 AND lod = $3 AND "
                              "valid_to IS NULL ORDER BY ix, iy, iz, part"),
                 pg::Params().Int64(map.id).Int64(static_cast<int64_t>(layer)).Int64(lod)));
    core::TileKey key;
    key.layer = layer;
    key.lod = lod;
    std::optional<TileAssembler> tile;
    auto flush = [&]() -> absl::Status {
      if (!tile.has_value()) return absl::OkStatus();
      STORAGE_ASSIGN_OR_RETURN(const TileData data, std::move(*tile).Finish());
      tile.reset();
      return visit(data);
    };
    for (int i = 0; i < rows.rows(); ++i) {
      key.ix = static_cast<int32_t>(rows.Int64(i, 0));
      key.iy = static_cast<int32_t>(rows.Int64(i, 1));
      key.iz = static_cast<int32_t>(rows.Int64(i, 2));
      if (tile.has_value() && tile->key() != key) STORAGE_RETURN_IF_ERROR(flush());
      if (!tile.has_value()) tile.emplace(key);
      AddPartRow(rows, i, 3, &*tile);
    }
    STORAGE_RETURN_IF_ERROR(flush());
    return bounds.latest;
  });
}

absl::StatusOr<std::vector<TileData>> PostgresMapStore::ListCurrentTiles(
    const std::string& map_name, core::Layer layer, int lod) {
  std::vector<TileData> tiles;
  STORAGE_RETURN_IF_ERROR(ForEachCurrentTile(map_name, layer, lod, [&tiles](const TileData& tile) {
                            tiles.push_back(tile);
                            return absl::OkStatus();
                          }).status());
  return tiles;
}

// ---------------------------------------------------------------------------------------------
// Read snapshots: the store's lock and one REPEATABLE READ transaction until destroyed.

class PostgresMapStore::Snapshot final : public MapStore::ReadSnapshot {
 public:
  Snapshot(PostgresMapStore* store, std::unique_ptr<pg::Transaction> txn, MapRecord map,
           VersionBounds bounds)
      : ReadSnapshot(std::move(map), VersionRange{bounds.oldest, bounds.latest}),
        store_(store),
        txn_(std::move(txn)),
        bounds_(bounds) {}
  ~Snapshot() override ABSL_NO_THREAD_SAFETY_ANALYSIS {
    txn_.reset();  // read only: the rollback ends the snapshot
    store_->mu_.Unlock();
  }
  absl::StatusOr<std::vector<TileInfo>> ListTiles(core::Layer layer, int lod, core::Version version,
                                                  const std::optional<TileBox>& box) override
      ABSL_NO_THREAD_SAFETY_ANALYSIS {
    return store_->ListTilesIn(map(), bounds_, layer, lod, version, box);
  }
  absl::StatusOr<std::vector<std::optional<TileInfo>>> GetTileInfos(
      const std::vector<core::TileKey>& keys,
      core::Version version) override ABSL_NO_THREAD_SAFETY_ANALYSIS {
    return store_->GetTileInfosIn(map(), bounds_, keys, version);
  }
  absl::StatusOr<TileData> GetTile(const core::TileKey& key,
                                   core::Version version) override ABSL_NO_THREAD_SAFETY_ANALYSIS {
    return store_->GetTileIn(map(), bounds_, key, version);
  }

 private:
  PostgresMapStore* const store_;
  std::unique_ptr<pg::Transaction> txn_;
  const VersionBounds bounds_;
};

absl::StatusOr<std::unique_ptr<MapStore::ReadSnapshot>> PostgresMapStore::BeginRead(
    const std::string& map_name) ABSL_NO_THREAD_SAFETY_ANALYSIS {
  mu_.Lock();
  absl::StatusOr<std::unique_ptr<ReadSnapshot>> snapshot =
      [&]() -> absl::StatusOr<std::unique_ptr<ReadSnapshot>> {
    STORAGE_ASSIGN_OR_RETURN(std::unique_ptr<pg::Transaction> txn,
                             pg::Transaction::Begin(db_.get(), pg::Transaction::Mode::kSnapshot));
    STORAGE_ASSIGN_OR_RETURN(MapRecord map, GetMapLocked(map_name));
    STORAGE_ASSIGN_OR_RETURN(const VersionBounds bounds, VersionBoundsLocked(map.id));
    return std::unique_ptr<ReadSnapshot>(
        new Snapshot(this, std::move(txn), std::move(map), bounds));
  }();
  if (!snapshot.ok()) mu_.Unlock();  // the transaction (if begun) rolled back already
  return snapshot;
}

// ---------------------------------------------------------------------------------------------
// History

absl::StatusOr<CompactionResult> PostgresMapStore::CompactHistory(const std::string& map_name,
                                                                  core::Version keep_from_version) {
  if (keep_from_version < 0) {
    return absl::InvalidArgumentError(
        absl::StrCat("keep_from_version ", keep_from_version, " is negative"));
  }
  return InWrite([&]() -> absl::StatusOr<CompactionResult> {
    STORAGE_ASSIGN_OR_RETURN(const MapRecord map, GetMapLocked(map_name, /*lock=*/true));
    STORAGE_ASSIGN_OR_RETURN(const VersionBounds bounds, VersionBoundsLocked(map.id));
    return CompactLocked(map, keep_from_version, bounds);
  });
}

absl::StatusOr<CompactionResult> PostgresMapStore::CompactLocked(const MapRecord& map,
                                                                 core::Version keep_from,
                                                                 const VersionBounds& bounds) {
  CompactionResult result;
  result.oldest_version = bounds.oldest;
  if (keep_from <= bounds.oldest) return result;
  STORAGE_RETURN_IF_ERROR(internal::CheckCompactionTarget(map, keep_from, bounds));
  const pg::Params params = pg::Params().Int64(map.id).Int64(keep_from);
  STORAGE_ASSIGN_OR_RETURN(
      const pg::Result tiles,
      db_->Run("DELETE FROM tiles WHERE map_id = $1 AND valid_to IS NOT NULL AND valid_to <= $2",
               params));
  result.tile_rows_deleted = static_cast<uint64_t>(tiles.Affected());
  STORAGE_ASSIGN_OR_RETURN(
      const pg::Result versions,
      db_->Run("DELETE FROM map_versions WHERE map_id = $1 AND version < $2", params));
  result.versions_deleted = static_cast<uint64_t>(versions.Affected());
  STORAGE_RETURN_IF_ERROR(
      db_->Run("UPDATE maps SET oldest_version = $2 WHERE id = $1", params).status());
  result.oldest_version = keep_from;
  return result;
}

// ---------------------------------------------------------------------------------------------
// Registrations

namespace {

absl::StatusOr<RegistrationRecord> RegistrationFromRow(const pg::Result& rows, int i) {
  RegistrationRecord record;
  record.scan_id = rows.Int64(i, 0);
  record.session_name = rows.Text(i, 1);
  record.robot_name = rows.Text(i, 2);
  record.seq = static_cast<uint64_t>(rows.Int64(i, 3));
  record.stamp_ns = rows.Int64(i, 4);
  if (!internal::ParseRegistrationStatus(rows.Text(i, 5), &record.status)) {
    return absl::DataLossError(
        absl::StrCat("scan ", record.scan_id, " has an unknown status '", rows.Text(i, 5), "'"));
  }
  record.reason = rows.Text(i, 6);
  record.guess = PoseFromColumns(rows, i, 7);
  record.corrected = PoseFromColumns(rows, i, 14);
  record.fitness = rows.Double(i, 21);
  record.iterations = static_cast<int>(rows.Int64(i, 22));
  record.version = rows.Int64(i, 23);
  record.registered_ns = rows.Int64(i, 24);
  return record;
}

}  // namespace

absl::StatusOr<std::vector<RegistrationRecord>> PostgresMapStore::GetRegistrations(
    const std::string& map_name, const std::string& session_name, core::Version version) {
  return InSnapshot([&]() -> absl::StatusOr<std::vector<RegistrationRecord>> {
    STORAGE_ASSIGN_OR_RETURN(const MapRecord map, GetMapLocked(map_name));
    int64_t session_id = 0;
    if (!session_name.empty()) {
      STORAGE_ASSIGN_OR_RETURN(session_id, SessionIdLocked(map, session_name));
    }
    STORAGE_ASSIGN_OR_RETURN(const core::Version at, VersionAtLocked(map, version));
    pg::Params params;
    params.Int64(map.id).Int64(at);
    if (!session_name.empty()) params.Int64(session_id);
    STORAGE_ASSIGN_OR_RETURN(
        const pg::Result rows,
        db_->Run(absl::StrCat(
                     "SELECT g.scan_id, s.name, r.name, sc.seq, sc.stamp_ns, g.status, g.reason, "
                     "g.guess_tx, g.guess_ty, g.guess_tz, g.guess_qx, g.guess_qy, g.guess_qz, "
                     "g.guess_qw, g.corr_tx, g.corr_ty, g.corr_tz, g.corr_qx, g.corr_qy, "
                     "g.corr_qz, g.corr_qw, g.fitness, g.iterations, g.version, g.registered_ns "
                     "FROM scan_registrations g JOIN scans sc ON sc.id = g.scan_id "
                     "JOIN sessions s ON s.id = sc.session_id JOIN robots r ON r.id = s.robot_id "
                     "WHERE g.map_id = $1 AND g.version <= $2 AND g.status <> 'pending'",
                     session_name.empty() ? "" : " AND sc.session_id = $3",
                     " ORDER BY s.name COLLATE \"C\", sc.seq"),
                 params));
    std::vector<RegistrationRecord> records;
    for (int i = 0; i < rows.rows(); ++i) {
      STORAGE_ASSIGN_OR_RETURN(RegistrationRecord record, RegistrationFromRow(rows, i));
      records.push_back(std::move(record));
    }
    return records;
  });
}

absl::StatusOr<RegistrationCounts> PostgresMapStore::RegistrationCountsLocked(int64_t map_id) {
  STORAGE_ASSIGN_OR_RETURN(
      const pg::Result rows,
      db_->Run("SELECT (SELECT COUNT(*) FROM scans WHERE map_id = $1), "
               "(SELECT COUNT(*) FROM scan_registrations WHERE map_id = $1 AND "
               "status = 'registered'), "
               "(SELECT COUNT(*) FROM scan_registrations WHERE map_id = $1 AND "
               "status = 'unregistered')",
               pg::Params().Int64(map_id)));
  RegistrationCounts counts;
  const auto scans = static_cast<uint64_t>(rows.Int64(0, 0));
  counts.registered = static_cast<uint64_t>(rows.Int64(0, 1));
  counts.unregistered = static_cast<uint64_t>(rows.Int64(0, 2));
  counts.pending = scans - counts.registered - counts.unregistered;
  return counts;
}

absl::StatusOr<RegistrationCounts> PostgresMapStore::GetRegistrationCounts(
    const std::string& map_name) {
  return InSnapshot([&]() -> absl::StatusOr<RegistrationCounts> {
    STORAGE_ASSIGN_OR_RETURN(const MapRecord map, GetMapLocked(map_name));
    return RegistrationCountsLocked(map.id);
  });
}

absl::StatusOr<std::vector<int64_t>> PostgresMapStore::ListScansWithoutRegistration(
    const std::string& map_name) {
  return InSnapshot([&]() -> absl::StatusOr<std::vector<int64_t>> {
    STORAGE_ASSIGN_OR_RETURN(const MapRecord map, GetMapLocked(map_name));
    STORAGE_ASSIGN_OR_RETURN(
        const pg::Result rows,
        db_->Run("SELECT sc.id FROM scans sc WHERE sc.map_id = $1 AND NOT EXISTS (SELECT 1 FROM "
                 "scan_registrations g WHERE g.scan_id = sc.id AND g.status <> 'pending') "
                 "ORDER BY sc.id",
                 pg::Params().Int64(map.id)));
    std::vector<int64_t> ids;
    for (int i = 0; i < rows.rows(); ++i) ids.push_back(rows.Int64(i, 0));
    return ids;
  });
}

}  // namespace hybridmap::storage
