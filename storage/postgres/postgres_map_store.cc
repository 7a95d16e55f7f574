// PostgresMapStore: opening and migrating the database, maps, robots, sessions and scans.
#include "storage/postgres/postgres_map_store.h"

#include <algorithm>
#include <iterator>
#include <utility>

#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"
#include "absl/strings/str_split.h"
#include "storage/postgres/pg.h"
#include "storage/postgres/postgres_map_store_impl.h"
#include "storage/postgres/schema_migrations.h"
#include "storage/status_macros.h"

namespace hybridmap::storage {
namespace pg_internal {

MapRecord MapFromRow(const pg::Result& rows, int row) {
  MapRecord map;
  map.id = rows.Int64(row, 0);
  map.name = rows.Text(row, 1);
  map.description = rows.Text(row, 2);
  map.created_ns = rows.Int64(row, 3);
  map.settings.registration_method = rows.Text(row, 4);
  map.settings.tile_edge_m = rows.Double(row, 5);
  map.settings.voxel_leaf_m = rows.Double(row, 6);
  map.settings.history_keep_versions = rows.Int64(row, 7);
  return map;
}

core::Pose PoseFromColumns(const pg::Result& rows, int row, int first) {
  core::Pose pose;
  pose.translation = Eigen::Vector3d(rows.Double(row, first), rows.Double(row, first + 1),
                                     rows.Double(row, first + 2));
  pose.rotation = Eigen::Quaterniond(rows.Double(row, first + 6), rows.Double(row, first + 3),
                                     rows.Double(row, first + 4), rows.Double(row, first + 5));
  return pose;
}

void AddPose(pg::Params* params, const core::Pose& pose) {
  params->Double(pose.translation.x()).Double(pose.translation.y()).Double(pose.translation.z());
  params->Double(pose.rotation.x()).Double(pose.rotation.y()).Double(pose.rotation.z());
  params->Double(pose.rotation.w());
}

}  // namespace pg_internal

namespace {

using internal::Annotate;
using internal::NowNs;
using pg_internal::kMapColumns;
using pg_internal::kMigrations;
using pg_internal::MapFromRow;
using pg_internal::PoseFromColumns;

static_assert(kMigrations[std::size(kMigrations) - 1].version == kPostgresSchemaVersion,
              "the last migration in storage/postgres/schema/ must produce kPostgresSchemaVersion");

// Key of the advisory lock that serialises migrations of one database (any constant unique to
// hybridmap: "hmap" in ASCII).
constexpr int64_t kMigrationLockKey = 0x686d6170;

// Reads meta.schema_version; 0 for a database without hybridmap tables (nothing applied yet).
absl::StatusOr<int> ReadSchemaVersion(pg::Connection* db) {
  STORAGE_ASSIGN_OR_RETURN(
      const pg::Result probe,
      db->Run("SELECT to_regclass('meta') IS NOT NULL, (SELECT count(*) FROM pg_tables "
              "WHERE schemaname = current_schema())"));
  if (!probe.Bool(0, 0)) {
    if (probe.Int64(0, 1) > 0) {
      return absl::FailedPreconditionError(
          "the PostgreSQL database has tables but no meta table: it is not a hybridmap one; "
          "point hybridmapd at another database");
    }
    return 0;
  }
  STORAGE_ASSIGN_OR_RETURN(const pg::Result get,
                           db->Run("SELECT value FROM meta WHERE key = 'schema_version'"));
  int version = 0;
  if (get.rows() != 1 || !absl::SimpleAtoi(get.Text(0, 0), &version) || version < 1) {
    return absl::DataLossError("meta.schema_version is missing or not a positive integer");
  }
  return version;
}

absl::Status CheckNotNewer(int version) {
  if (version <= kPostgresSchemaVersion) return absl::OkStatus();
  return absl::FailedPreconditionError(
      absl::StrCat("database schema version ", version, " is newer than this hybridmapd supports (",
                   kPostgresSchemaVersion, "); upgrade hybridmapd"));
}

// Applies one migration in a transaction of its own under the migration lock, re-reading the
// version there (another process may have migrated meanwhile).
absl::Status ApplyMigration(pg::Connection* db, const pg_internal::Migration& migration) {
  STORAGE_ASSIGN_OR_RETURN(std::unique_ptr<pg::Transaction> txn,
                           pg::Transaction::Begin(db, pg::Transaction::Mode::kWrite));
  STORAGE_RETURN_IF_ERROR(
      db->Run("SELECT pg_advisory_xact_lock($1)", pg::Params().Int64(kMigrationLockKey)).status());
  STORAGE_ASSIGN_OR_RETURN(const int version, ReadSchemaVersion(db));
  STORAGE_RETURN_IF_ERROR(CheckNotNewer(version));
  if (version >= migration.version) return absl::OkStatus();  // rolls back an empty transaction
  if (version != migration.version - 1) {
    return absl::InternalError(absl::StrCat("migration ", migration.file, " expects version ",
                                            migration.version - 1, ", found ", version));
  }
  STORAGE_RETURN_IF_ERROR(
      db->Exec(migration.sql, absl::StrCat("applying schema migration ", migration.file)));
  STORAGE_RETURN_IF_ERROR(
      db->Run("INSERT INTO meta(key, value) VALUES ('schema_version', $1) ON CONFLICT (key) DO "
              "UPDATE SET value = excluded.value",
              pg::Params().Text(std::to_string(migration.version)))
          .status());
  return txn->Commit();
}

absl::Status Migrate(pg::Connection* db, int known_version) {
  for (const pg_internal::Migration& migration : kMigrations) {
    if (migration.version <= known_version) continue;
    STORAGE_RETURN_IF_ERROR(ApplyMigration(db, migration));
  }
  return absl::OkStatus();
}

// Columns of a scan row, in ScanFromRow's order, then the payload.
constexpr absl::string_view kScanColumns =
    "sc.id, m.name, r.name, s.name, sc.seq, sc.stamp_ns, sc.received_ns, sc.sensor_kind, "
    "sc.odom_tx, sc.odom_ty, sc.odom_tz, sc.odom_qx, sc.odom_qy, sc.odom_qz, sc.odom_qw, "
    "sc.ext_tx, sc.ext_ty, sc.ext_tz, sc.ext_qx, sc.ext_qy, sc.ext_qz, sc.ext_qw, "
    "sc.codec, sc.codec_version, sc.point_count, sc.quantization_bits, sc.has_intensity, "
    "s.own_odom_frame, sc.payload_crc32, ";
constexpr absl::string_view kScanJoins =
    " FROM scans sc JOIN sessions s ON s.id = sc.session_id JOIN robots r ON r.id = s.robot_id"
    " JOIN maps m ON m.id = sc.map_id WHERE sc.map_id = $1";

ScanRecord ScanFromRow(const pg::Result& rows, int row) {
  ScanRecord scan;
  scan.id = rows.Int64(row, 0);
  scan.map_name = rows.Text(row, 1);
  scan.robot_name = rows.Text(row, 2);
  scan.session_name = rows.Text(row, 3);
  scan.seq = static_cast<uint64_t>(rows.Int64(row, 4));
  scan.stamp_ns = rows.Int64(row, 5);
  scan.received_ns = rows.Int64(row, 6);
  scan.sensor_kind = static_cast<int>(rows.Int64(row, 7));
  scan.odom_pose = PoseFromColumns(rows, row, 8);
  scan.extrinsic = PoseFromColumns(rows, row, 15);
  scan.codec = rows.Text(row, 22);
  scan.codec_version = rows.Text(row, 23);
  scan.point_count = static_cast<uint32_t>(rows.Int64(row, 24));
  scan.quantization_bits = static_cast<int>(rows.Int64(row, 25));
  scan.has_intensity = rows.Bool(row, 26);
  scan.own_odom_frame = rows.Bool(row, 27);
  scan.payload_crc32 = static_cast<uint32_t>(rows.Int64(row, 28));
  scan.payload = rows.Text(row, 29);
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
    "FROM sessions s JOIN robots r ON r.id = s.robot_id WHERE s.map_id = $1";

SessionRecord SessionFromRow(const pg::Result& rows, int row) {
  SessionRecord session;
  session.session_name = rows.Text(row, 0);
  session.robot_name = rows.Text(row, 1);
  session.scan_count = static_cast<uint64_t>(rows.Int64(row, 2));
  session.last_seq = static_cast<uint64_t>(rows.Int64(row, 3));
  session.first_stamp_ns = rows.Int64(row, 4);  // NULL reads as 0
  session.last_stamp_ns = rows.Int64(row, 5);
  session.own_odom_frame = rows.Bool(row, 6);
  session.fingerprint = rows.Text(row, 7);
  session.owner = rows.Text(row, 8);
  session.first_missing_seq = static_cast<uint64_t>(rows.Int64(row, 9));
  return session;
}

}  // namespace

// ---------------------------------------------------------------------------------------------

absl::StatusOr<std::unique_ptr<PostgresMapStore>> PostgresMapStore::Open(
    const PostgresOptions& options) {
  if (options.conninfo.empty()) return absl::InvalidArgumentError("PostgreSQL conninfo is empty");
  STORAGE_ASSIGN_OR_RETURN(std::unique_ptr<pg::Connection> db,
                           pg::Connection::Open(options.conninfo));
  STORAGE_RETURN_IF_ERROR(db->Configure("SET client_min_messages = warning"));
  if (options.read_only) {
    STORAGE_RETURN_IF_ERROR(db->Configure("SET default_transaction_read_only = on"));
  }
  absl::StatusOr<int> version = ReadSchemaVersion(db.get());
  STORAGE_RETURN_IF_ERROR(Annotate(version.status(), "opening the PostgreSQL map store"));
  STORAGE_RETURN_IF_ERROR(CheckNotNewer(*version));
  if (options.read_only && *version < kPostgresSchemaVersion) {
    return absl::FailedPreconditionError(
        absl::StrCat("database schema version ", *version, " is older than this hybridmapd needs (",
                     kPostgresSchemaVersion, "); open it read-write once to migrate it"));
  }
  if (!options.read_only) {
    STORAGE_RETURN_IF_ERROR(
        Annotate(Migrate(db.get(), *version), "migrating the PostgreSQL map store"));
  }
  return std::unique_ptr<PostgresMapStore>(new PostgresMapStore(std::move(db)));
}

PostgresMapStore::PostgresMapStore(std::unique_ptr<pg::Connection> connection)
    : db_(std::move(connection)) {}
PostgresMapStore::~PostgresMapStore() = default;

absl::StatusOr<MapRecord> PostgresMapStore::CreateMap(const std::string& name,
                                                      const std::string& description,
                                                      const MapSettings& settings) {
  if (name.empty()) return absl::InvalidArgumentError("map name is empty");
  STORAGE_RETURN_IF_ERROR(internal::ValidateMapSettings(settings));
  MapRecord map{0, name, description, NowNs(), settings};
  return InWrite([&]() -> absl::StatusOr<MapRecord> {
    absl::StatusOr<pg::Result> inserted = db_->Run(
        "INSERT INTO maps(name, description, created_ns, registration_method, tile_edge_m, "
        "voxel_leaf_m, history_keep_versions) VALUES ($1,$2,$3,$4,$5,$6,$7) RETURNING id",
        pg::Params()
            .Text(map.name)
            .Text(map.description)
            .Int64(map.created_ns)
            .Text(settings.registration_method)
            .Double(settings.tile_edge_m)
            .Double(settings.voxel_leaf_m)
            .Int64(settings.history_keep_versions));
    if (absl::IsAlreadyExists(inserted.status())) {
      return absl::AlreadyExistsError(absl::StrCat("map '", name, "' already exists"));
    }
    STORAGE_RETURN_IF_ERROR(inserted.status());
    map.id = inserted->Int64(0, 0);
    return map;
  });
}

absl::StatusOr<MapDeletion> PostgresMapStore::DeleteMap(const std::string& map_name) {
  return InWrite([&]() -> absl::StatusOr<MapDeletion> {
    // FOR UPDATE: a concurrent insert of a scan or a version of the map (which takes a key share
    // of its row) waits for this transaction, then finds no map.
    STORAGE_ASSIGN_OR_RETURN(
        const pg::Result found,
        db_->Run("SELECT id FROM maps WHERE name = $1 FOR UPDATE", pg::Params().Text(map_name)));
    if (found.rows() == 0) return internal::MapNotFound(map_name);
    const int64_t id = found.Int64(0, 0);
    MapDeletion deleted;
    for (const internal::MapTable& t : internal::kMapTables) {
      STORAGE_ASSIGN_OR_RETURN(
          const pg::Result removed,
          db_->Run(absl::StrCat("DELETE FROM ", t.table, " WHERE ", t.column, " = $1"),
                   pg::Params().Int64(id)));
      if (t.count != nullptr) deleted.*t.count = static_cast<uint64_t>(removed.Affected());
    }
    return deleted;
  });
}

absl::Status PostgresMapStore::SetMapSettings(const std::string& map_name,
                                              const MapSettings& settings) {
  STORAGE_RETURN_IF_ERROR(internal::ValidateMapSettings(settings));
  return InWrite([&]() -> absl::Status {
    STORAGE_ASSIGN_OR_RETURN(const MapRecord map, GetMapLocked(map_name, /*lock=*/true));
    STORAGE_ASSIGN_OR_RETURN(const VersionBounds bounds, VersionBoundsLocked(map.id));
    STORAGE_RETURN_IF_ERROR(internal::CheckSettingsChange(map, settings, bounds.latest));
    return db_
        ->Run(
            "UPDATE maps SET registration_method = $1, tile_edge_m = $2, "
            "voxel_leaf_m = $3, history_keep_versions = $4 WHERE id = $5",
            pg::Params()
                .Text(settings.registration_method)
                .Double(settings.tile_edge_m)
                .Double(settings.voxel_leaf_m)
                .Int64(settings.history_keep_versions)
                .Int64(map.id))
        .status();
  });
}

absl::StatusOr<std::vector<MapRecord>> PostgresMapStore::ListMaps() {
  return InSnapshot([&]() -> absl::StatusOr<std::vector<MapRecord>> {
    STORAGE_ASSIGN_OR_RETURN(
        const pg::Result rows,
        db_->Run(absl::StrCat("SELECT ", kMapColumns, " FROM maps ORDER BY name COLLATE \"C\"")));
    std::vector<MapRecord> maps;
    for (int i = 0; i < rows.rows(); ++i) maps.push_back(MapFromRow(rows, i));
    return maps;
  });
}

absl::StatusOr<MapRecord> PostgresMapStore::GetMap(const std::string& name) {
  absl::MutexLock lock(&mu_);
  return GetMapLocked(name);
}

absl::StatusOr<MapRecord> PostgresMapStore::GetMapLocked(const std::string& name, bool lock) {
  static const std::string kGet =
      absl::StrCat("SELECT ", kMapColumns, " FROM maps WHERE name = $1");
  static const std::string kGetForUpdate = kGet + " FOR NO KEY UPDATE";
  STORAGE_ASSIGN_OR_RETURN(const pg::Result rows,
                           db_->Run(lock ? kGetForUpdate : kGet, pg::Params().Text(name)));
  if (rows.rows() == 0) return internal::MapNotFound(name);
  return MapFromRow(rows, 0);
}

absl::StatusOr<int64_t> PostgresMapStore::SessionIdLocked(const MapRecord& map,
                                                          const std::string& session_name) {
  STORAGE_ASSIGN_OR_RETURN(const pg::Result rows,
                           db_->Run("SELECT id FROM sessions WHERE map_id = $1 AND name = $2",
                                    pg::Params().Int64(map.id).Text(session_name)));
  if (rows.rows() == 0) return internal::SessionNotFound(map.name, session_name);
  return rows.Int64(0, 0);
}

absl::StatusOr<InsertResult> PostgresMapStore::InsertScan(const ScanRecord& scan) {
  STORAGE_RETURN_IF_ERROR(internal::ValidateScan(scan));
  return InWrite([&] { return InsertScanLocked(scan); });
}

absl::StatusOr<int64_t> PostgresMapStore::NewSessionLocked(const MapRecord& map,
                                                           const ScanRecord& scan, int64_t now_ns) {
  // Robots are deployment-wide: another map's writer may create the same one meanwhile.
  STORAGE_RETURN_IF_ERROR(db_->Run("INSERT INTO robots(name, created_ns) VALUES ($1, $2) "
                                   "ON CONFLICT (name) DO NOTHING",
                                   pg::Params().Text(scan.robot_name).Int64(now_ns))
                              .status());
  STORAGE_ASSIGN_OR_RETURN(
      const pg::Result session,
      db_->Run("INSERT INTO sessions(map_id, robot_id, name, created_ns, own_odom_frame, "
               "fingerprint, owner) SELECT $1, id, $3, $4, $5, $6, $7 FROM robots WHERE name = $2 "
               "RETURNING id",
               pg::Params()
                   .Int64(map.id)
                   .Text(scan.robot_name)
                   .Text(scan.session_name)
                   .Int64(now_ns)
                   .Bool(scan.own_odom_frame)
                   .Text(scan.session_fingerprint)
                   .Text(scan.session_owner)));
  if (session.rows() != 1) return absl::InternalError("the session's robot row is missing");
  return session.Int64(0, 0);
}

absl::StatusOr<InsertResult> PostgresMapStore::InsertScanLocked(const ScanRecord& scan) {
  const int64_t now_ns = NowNs();
  STORAGE_ASSIGN_OR_RETURN(const MapRecord map, GetMapLocked(scan.map_name, /*lock=*/true));
  const auto seq = static_cast<int64_t>(scan.seq);
  STORAGE_ASSIGN_OR_RETURN(
      const pg::Result found,
      db_->Run("SELECT s.id, r.name, (SELECT MAX(seq) FROM scans WHERE session_id = s.id), "
               "s.own_odom_frame, (SELECT id FROM scans WHERE session_id = s.id AND seq = $3), "
               "s.fingerprint, s.owner FROM sessions s JOIN robots r ON r.id = s.robot_id "
               "WHERE s.map_id = $1 AND s.name = $2",
               pg::Params().Int64(map.id).Text(scan.session_name).Int64(seq)));
  int64_t session_id = 0;
  if (found.rows() == 1) {
    session_id = found.Int64(0, 0);
    STORAGE_RETURN_IF_ERROR(internal::CheckSessionBinding(
        scan, {found.Text(0, 1), found.Bool(0, 3), found.Text(0, 5), found.Text(0, 6)}));
    if (!found.IsNull(0, 4)) return InsertResult{found.Int64(0, 4), true};
    const int64_t max_seq = found.IsNull(0, 2) ? 0 : found.Int64(0, 2);
    if (!found.IsNull(0, 2) && seq < max_seq) return internal::SeqBelowLast(scan, max_seq);
    STORAGE_RETURN_IF_ERROR(internal::CheckSeqAdvance(scan, max_seq));
  } else {
    STORAGE_RETURN_IF_ERROR(internal::CheckSeqAdvance(scan, 0));
    STORAGE_ASSIGN_OR_RETURN(session_id, NewSessionLocked(map, scan, now_ns));
  }
  pg::Params params;
  params.Int64(map.id).Int64(session_id).Int64(seq).Int64(scan.stamp_ns);
  params.Int64(scan.received_ns != 0 ? scan.received_ns : now_ns).Int64(scan.sensor_kind);
  pg_internal::AddPose(&params, scan.odom_pose);
  pg_internal::AddPose(&params, scan.extrinsic);
  params.Text(scan.codec).Text(scan.codec_version).Int64(scan.point_count);
  params.Int64(scan.quantization_bits).Bool(scan.has_intensity).Int64(scan.payload_crc32);
  params.Int64(static_cast<int64_t>(scan.payload.size())).Bytes(scan.payload);
  STORAGE_ASSIGN_OR_RETURN(
      const pg::Result inserted,
      db_->Run("INSERT INTO scans(map_id, session_id, seq, stamp_ns, received_ns, sensor_kind, "
               "odom_tx, odom_ty, odom_tz, odom_qx, odom_qy, odom_qz, odom_qw, "
               "ext_tx, ext_ty, ext_tz, ext_qx, ext_qy, ext_qz, ext_qw, "
               "codec, codec_version, point_count, quantization_bits, has_intensity, "
               "payload_crc32, payload_bytes, payload) VALUES ($1,$2,$3,$4,$5,$6, "
               "$7,$8,$9,$10,$11,$12,$13, $14,$15,$16,$17,$18,$19,$20, "
               "$21,$22,$23,$24,$25,$26,$27,$28) RETURNING id",
               params,
               absl::StrCat("storing seq ", scan.seq, " of session '", scan.session_name, "'")));
  return InsertResult{inserted.Int64(0, 0), false};
}

absl::StatusOr<std::vector<SessionRecord>> PostgresMapStore::SessionsLocked(
    int64_t map_id, const std::string& session_name) {
  static const std::string kAll =
      absl::StrCat("SELECT ", kSessionColumns, " ORDER BY s.name COLLATE \"C\"");
  static const std::string kOne = absl::StrCat("SELECT ", kSessionColumns, " AND s.name = $2");
  pg::Params params;
  params.Int64(map_id);
  if (!session_name.empty()) params.Text(session_name);
  STORAGE_ASSIGN_OR_RETURN(const pg::Result rows,
                           db_->Run(session_name.empty() ? kAll : kOne, params));
  std::vector<SessionRecord> sessions;
  for (int i = 0; i < rows.rows(); ++i) sessions.push_back(SessionFromRow(rows, i));
  return sessions;
}

absl::StatusOr<SessionRecord> PostgresMapStore::GetSession(const std::string& map_name,
                                                           const std::string& session_name) {
  return InSnapshot([&]() -> absl::StatusOr<SessionRecord> {
    STORAGE_ASSIGN_OR_RETURN(const MapRecord map, GetMapLocked(map_name));
    if (session_name.empty()) return internal::SessionNotFound(map_name, session_name);
    STORAGE_ASSIGN_OR_RETURN(std::vector<SessionRecord> sessions,
                             SessionsLocked(map.id, session_name));
    if (sessions.empty()) return internal::SessionNotFound(map_name, session_name);
    return std::move(sessions.front());
  });
}

absl::Status PostgresMapStore::ScanTotalsLocked(MapStats* stats) {
  STORAGE_ASSIGN_OR_RETURN(
      const pg::Result totals,
      db_->Run("SELECT COUNT(*), COALESCE(SUM(payload_bytes), 0)::bigint, "
               "COALESCE(SUM(point_count), 0)::bigint FROM scans WHERE map_id = $1",
               pg::Params().Int64(stats->map.id)));
  stats->scans = static_cast<uint64_t>(totals.Int64(0, 0));
  stats->payload_bytes = static_cast<uint64_t>(totals.Int64(0, 1));
  stats->points = static_cast<uint64_t>(totals.Int64(0, 2));
  STORAGE_ASSIGN_OR_RETURN(
      const pg::Result robots,
      db_->Run("SELECT name FROM robots WHERE id IN (SELECT robot_id FROM sessions WHERE "
               "map_id = $1) ORDER BY name COLLATE \"C\"",
               pg::Params().Int64(stats->map.id)));
  for (int i = 0; i < robots.rows(); ++i) stats->robot_names.push_back(robots.Text(i, 0));
  return absl::OkStatus();
}

absl::StatusOr<MapStats> PostgresMapStore::GetMapStats(const std::string& map_name) {
  // One snapshot for every query, so the numbers agree with each other.
  return InSnapshot([&]() -> absl::StatusOr<MapStats> {
    MapStats stats;
    STORAGE_ASSIGN_OR_RETURN(stats.map, GetMapLocked(map_name));
    STORAGE_RETURN_IF_ERROR(ScanTotalsLocked(&stats));
    STORAGE_ASSIGN_OR_RETURN(stats.session_list, SessionsLocked(stats.map.id, ""));
    stats.robots = stats.robot_names.size();
    stats.sessions = stats.session_list.size();
    STORAGE_ASSIGN_OR_RETURN(const VersionBounds bounds, VersionBoundsLocked(stats.map.id));
    stats.latest_version = bounds.latest;
    stats.oldest_version = bounds.oldest;
    STORAGE_ASSIGN_OR_RETURN(const RegistrationCounts counts,
                             RegistrationCountsLocked(stats.map.id));
    stats.registered = counts.registered;
    stats.unregistered = counts.unregistered;
    stats.pending = counts.pending;
    return stats;
  });
}

absl::StatusOr<std::vector<ScanRecord>> PostgresMapStore::ListScans(const std::string& map_name,
                                                                    const std::string& session_name,
                                                                    bool with_payload) {
  return InSnapshot([&]() -> absl::StatusOr<std::vector<ScanRecord>> {
    STORAGE_ASSIGN_OR_RETURN(const MapRecord map, GetMapLocked(map_name));
    pg::Params params;
    params.Int64(map.id);
    if (!session_name.empty()) {
      STORAGE_ASSIGN_OR_RETURN(const int64_t session_id, SessionIdLocked(map, session_name));
      params.Int64(session_id);
    }
    const std::string sql =
        absl::StrCat("SELECT ", kScanColumns, with_payload ? "sc.payload" : "''::bytea", kScanJoins,
                     session_name.empty() ? "" : " AND sc.session_id = $2", " ORDER BY sc.id");
    STORAGE_ASSIGN_OR_RETURN(const pg::Result rows, db_->Run(sql, params));
    std::vector<ScanRecord> scans;
    for (int i = 0; i < rows.rows(); ++i) scans.push_back(ScanFromRow(rows, i));
    return scans;
  });
}

absl::StatusOr<std::vector<ScanRecord>> PostgresMapStore::ListScansById(
    const std::string& map_name, const std::vector<int64_t>& ids) {
  return InSnapshot([&]() -> absl::StatusOr<std::vector<ScanRecord>> {
    STORAGE_ASSIGN_OR_RETURN(const MapRecord map, GetMapLocked(map_name));
    static const std::string kGet =
        absl::StrCat("SELECT ", kScanColumns, "sc.payload", kScanJoins, " AND sc.id = $2");
    std::vector<ScanRecord> scans;
    for (const int64_t id : ids) {
      STORAGE_ASSIGN_OR_RETURN(const pg::Result rows,
                               db_->Run(kGet, pg::Params().Int64(map.id).Int64(id)));
      if (rows.rows() == 1) scans.push_back(ScanFromRow(rows, 0));
    }
    return scans;
  });
}

absl::StatusOr<int> PostgresMapStore::SchemaVersion() {
  absl::MutexLock lock(&mu_);
  return ReadSchemaVersion(db_.get());
}

// ---------------------------------------------------------------------------------------------

absl::StatusOr<std::unique_ptr<MapStore>> PostgresBackend::Open(bool read_only) const {
  PostgresOptions options;
  options.conninfo = conninfo_;
  options.read_only = read_only;
  absl::StatusOr<std::unique_ptr<PostgresMapStore>> store = PostgresMapStore::Open(options);
  if (!store.ok()) return store.status();
  return std::unique_ptr<MapStore>(std::move(*store));
}

}  // namespace hybridmap::storage
