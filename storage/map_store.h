// The SQLite map store: maps, robots, sessions and the raw scans robots uploaded.
//
// One file per deployment, WAL mode. A MapStore owns exactly one connection and serialises the
// calls made on it with an internal mutex, so it is safe to share, but writers and readers that
// must not wait on each other open a MapStore each (WAL lets readers run beside the one writer).
// Every call returns absl::Status; nothing here aborts on bad data.
#ifndef HYBRIDMAP_STORAGE_MAP_STORE_H_
#define HYBRIDMAP_STORAGE_MAP_STORE_H_

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "core/pose.h"

namespace hybridmap::storage {

// The schema version this code writes and reads. A database with a newer version is refused.
inline constexpr int kSchemaVersion = 1;

struct MapRecord {
  int64_t id = 0;
  std::string name;
  std::string description;
  int64_t created_ns = 0;
};

// One stored scan, as uploaded: the compressed payload is kept byte for byte.
struct ScanRecord {
  int64_t id = 0;  // assigned by InsertScan
  std::string map_name;
  std::string robot_name;
  std::string session_name;
  uint64_t seq = 0;
  int64_t stamp_ns = 0;
  int64_t received_ns = 0;  // server clock; set by InsertScan when 0
  int sensor_kind = 0;      // hybridmap.v1.SensorKind value
  core::Pose odom_pose;     // map ← base
  core::Pose extrinsic;     // base ← sensor
  std::string codec;
  std::string codec_version;
  uint32_t point_count = 0;
  int quantization_bits = 0;
  bool has_intensity = false;
  uint32_t payload_crc32 = 0;
  std::string payload;
};

struct InsertResult {
  int64_t scan_id = 0;
  bool duplicate = false;  // (session, seq) was already stored; nothing was written
};

struct SessionRecord {
  std::string session_name;
  std::string robot_name;
  uint64_t scan_count = 0;
  uint64_t last_seq = 0;
  int64_t first_stamp_ns = 0;
  int64_t last_stamp_ns = 0;
};

struct MapStats {
  MapRecord map;
  uint64_t scans = 0;
  uint64_t robots = 0;
  uint64_t sessions = 0;
  uint64_t payload_bytes = 0;
  uint64_t points = 0;
  std::vector<std::string> robot_names;     // sorted
  std::vector<SessionRecord> session_list;  // sorted by name
};

struct MapStoreOptions {
  std::string path;
  int busy_timeout_ms = 5000;
  // FULL: a committed scan survives power loss. NORMAL: survives a crash of the process only.
  bool synchronous_full = true;
  bool read_only = false;
};

class MapStore {
 public:
  // Opens (creating when absent and not read_only) and migrates the database to kSchemaVersion.
  // FAILED_PRECONDITION for a database written by newer code; UNAVAILABLE/INTERNAL for I/O errors.
  static absl::StatusOr<std::unique_ptr<MapStore>> Open(const MapStoreOptions& options);
  ~MapStore();
  MapStore(const MapStore&) = delete;
  MapStore& operator=(const MapStore&) = delete;

  // ALREADY_EXISTS when taken.
  absl::StatusOr<MapRecord> CreateMap(const std::string& name, const std::string& description);
  absl::StatusOr<std::vector<MapRecord>> ListMaps();
  // NOT_FOUND for an unknown map.
  absl::StatusOr<MapRecord> GetMap(const std::string& name);

  // Stores one scan in one transaction; returns only after the commit. Creates robot and session
  // on first use. NOT_FOUND: unknown map. FAILED_PRECONDITION: session bound to another robot, or
  // seq below the session's last stored seq. An already stored (session, seq) is not an error:
  // returns its id with duplicate = true and writes nothing.
  absl::StatusOr<InsertResult> InsertScan(const ScanRecord& scan);

  // NOT_FOUND for an unknown map or session.
  absl::StatusOr<SessionRecord> GetSession(const std::string& map_name,
                                           const std::string& session_name);
  absl::StatusOr<MapStats> GetMapStats(const std::string& map_name);
  // Scans of a map (all sessions when session_name is empty), ordered by id. With
  // with_payload = false the payload field is left empty.
  absl::StatusOr<std::vector<ScanRecord>> ListScans(const std::string& map_name,
                                                    const std::string& session_name,
                                                    bool with_payload);
  // `PRAGMA integrity_check`: "ok" when the file is sound.
  absl::StatusOr<std::string> IntegrityCheck();
  // Schema version stored in the file.
  absl::StatusOr<int> SchemaVersion();

 private:
  class Impl;
  explicit MapStore(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

}  // namespace hybridmap::storage

#endif  // HYBRIDMAP_STORAGE_MAP_STORE_H_
