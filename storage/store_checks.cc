#include "storage/store_checks.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <set>
#include <utility>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"
#include "storage/status_macros.h"

namespace hybridmap::storage::internal {
namespace {

constexpr size_t kMaxModelNameBytes = 64;
constexpr size_t kMaxTokenIdBytes = 64;
constexpr size_t kSha256Bytes = 32;

absl::Status ValidateTile(const TileWrite& tile) {
  STORAGE_RETURN_IF_ERROR(ValidateKey(tile.key));
  const std::string name = tile.key.ToString();
  if (tile.parts.empty() || tile.parts.size() > kMaxTileParts) {
    return absl::InvalidArgumentError(absl::StrCat("tile ", name, " has ", tile.parts.size(),
                                                   " parts; 1..", kMaxTileParts, " allowed"));
  }
  for (size_t i = 0; i < tile.parts.size(); ++i) {
    const TilePart& part = tile.parts[i];
    if (part.payload.size() > kMaxTilePartBytes) {
      return absl::InvalidArgumentError(
          absl::StrCat("part ", i, " of tile ", name, " is ", part.payload.size(),
                       " bytes, above the limit of ", kMaxTilePartBytes, "; split the tile"));
    }
    if (part.codec.empty() || part.codec_version.empty()) {
      return absl::InvalidArgumentError(
          absl::StrCat("part ", i, " of tile ", name, " has no codec or codec version"));
    }
  }
  return absl::OkStatus();
}

absl::Status ValidateRegistration(const ScanRegistration& registration) {
  const std::string scan = absl::StrCat("registration of scan ", registration.scan_id);
  if (registration.scan_id <= 0) {
    return absl::InvalidArgumentError(absl::StrCat(scan, ": scan id must be positive"));
  }
  if (!IsFinite(registration.guess) || !IsFinite(registration.corrected)) {
    return absl::InvalidArgumentError(absl::StrCat(scan, ": pose has a non-finite component"));
  }
  if (!std::isfinite(registration.fitness)) {
    return absl::InvalidArgumentError(absl::StrCat(scan, ": fitness is not finite"));
  }
  if (registration.iterations < 0) {
    return absl::InvalidArgumentError(absl::StrCat(scan, ": negative iteration count"));
  }
  if (static_cast<int>(registration.status) > static_cast<int>(RegistrationStatus::kUnregistered)) {
    return absl::InvalidArgumentError(absl::StrCat(scan, ": unknown status"));
  }
  return absl::OkStatus();
}

absl::Status KeyTwice(const core::TileKey& key) {
  return absl::InvalidArgumentError(
      absl::StrCat("tile ", key.ToString(), " appears twice in one commit"));
}

}  // namespace

int64_t NowNs() {
  return std::chrono::duration_cast<std::chrono::nanoseconds>(
             std::chrono::system_clock::now().time_since_epoch())
      .count();
}

bool IsFinite(const core::Pose& pose) {
  return pose.translation.allFinite() && pose.rotation.coeffs().allFinite();
}

absl::Status Annotate(const absl::Status& status, absl::string_view prefix) {
  if (status.ok()) return status;
  return absl::Status(status.code(), absl::StrCat(prefix, ": ", status.message()));
}

absl::Status MapNotFound(const std::string& map_name) {
  return absl::NotFoundError(absl::StrCat("map '", map_name, "' does not exist"));
}

absl::Status SessionNotFound(const std::string& map_name, const std::string& session_name) {
  return absl::NotFoundError(
      absl::StrCat("session '", session_name, "' does not exist in map '", map_name, "'"));
}

absl::Status ValidateMapSettings(const MapSettings& settings) {
  if (!IsRegistrationMethod(settings.registration_method)) {
    return absl::InvalidArgumentError(
        absl::StrCat("unknown registration method '", settings.registration_method,
                     "' (known: ", absl::StrJoin(kRegistrationMethods, ", "), ")"));
  }
  if (!(settings.tile_edge_m > 0.0) || !std::isfinite(settings.tile_edge_m)) {
    return absl::InvalidArgumentError(
        absl::StrCat("tile_edge_m must be a positive length, got ", settings.tile_edge_m));
  }
  if (!(settings.voxel_leaf_m > 0.0) || !std::isfinite(settings.voxel_leaf_m)) {
    return absl::InvalidArgumentError(
        absl::StrCat("voxel_leaf_m must be a positive length, got ", settings.voxel_leaf_m));
  }
  if (settings.history_keep_versions < 0) {
    return absl::InvalidArgumentError(absl::StrCat(
        "history_keep_versions must be >= 0 (0 keeps all), got ", settings.history_keep_versions));
  }
  return absl::OkStatus();
}

absl::Status CheckSettingsChange(const MapRecord& map, const MapSettings& settings,
                                 core::Version latest) {
  const bool geometry_changes = settings.tile_edge_m != map.settings.tile_edge_m ||
                                settings.voxel_leaf_m != map.settings.voxel_leaf_m;
  if (geometry_changes && latest > 0) {
    return absl::FailedPreconditionError(
        absl::StrCat("map '", map.name, "' has ", latest,
                     " version(s): its tile_edge_m and voxel_leaf_m can no longer change"));
  }
  return absl::OkStatus();
}

absl::Status ValidateScan(const ScanRecord& scan) {
  if (scan.map_name.empty() || scan.robot_name.empty() || scan.session_name.empty()) {
    return absl::InvalidArgumentError("scan needs a map, a robot and a session name");
  }
  if (scan.seq > static_cast<uint64_t>(INT64_MAX)) {
    return absl::InvalidArgumentError(absl::StrCat("seq ", scan.seq, " is above INT64_MAX"));
  }
  if (!IsFinite(scan.odom_pose) || !IsFinite(scan.extrinsic)) {
    return absl::InvalidArgumentError("scan pose has a non-finite component");
  }
  return absl::OkStatus();
}

absl::Status CheckSessionBinding(const ScanRecord& scan, const BoundSession& bound) {
  const std::string session =
      absl::StrCat("session '", scan.session_name, "' of map '", scan.map_name, "'");
  if (bound.robot != scan.robot_name) {
    return absl::FailedPreconditionError(absl::StrCat(session, " is bound to robot '", bound.robot,
                                                      "'; robot '", scan.robot_name,
                                                      "' cannot upload to it"));
  }
  if (!bound.owner.empty() && bound.owner != scan.session_owner) {
    return absl::PermissionDeniedError(absl::StrCat(session, " was opened by token '", bound.owner,
                                                    "'; token '", scan.session_owner,
                                                    "' cannot upload to it (start a new session)"));
  }
  if (bound.own_odom_frame != scan.own_odom_frame) {
    return absl::FailedPreconditionError(absl::StrCat(
        session, " was started ", bound.own_odom_frame ? "with" : "without",
        " own_odom_frame and keeps one odometry frame; start a new session for odometry in ",
        scan.own_odom_frame ? "the robot's own frame" : "the map frame"));
  }
  if (!bound.fingerprint.empty() && !scan.session_fingerprint.empty() &&
      bound.fingerprint != scan.session_fingerprint) {
    return absl::FailedPreconditionError(absl::StrCat(
        session, " holds another recording (fingerprint ", bound.fingerprint, ", this scan's ",
        scan.session_fingerprint, "); upload this one as a new session"));
  }
  return absl::OkStatus();
}

absl::Status CheckSeqAdvance(const ScanRecord& scan, int64_t max_seq) {
  if (scan.seq <= static_cast<uint64_t>(max_seq) + kMaxSeqAdvance) return absl::OkStatus();
  return absl::InvalidArgumentError(
      absl::StrCat("seq ", scan.seq, " of session '", scan.session_name, "' is more than ",
                   kMaxSeqAdvance, " past its last stored seq ", max_seq,
                   " (the window a session may advance by); send seq ", max_seq + 1, " next"));
}

absl::Status SeqBelowLast(const ScanRecord& scan, int64_t max_seq) {
  return absl::FailedPreconditionError(absl::StrCat(
      "seq ", scan.seq, " of session '", scan.session_name, "' is below its last stored seq ",
      max_seq,
      " and was never stored: a session's gaps are not filled later; upload the rest as a new "
      "session"));
}

bool ParseRegistrationStatus(const std::string& name, RegistrationStatus* status) {
  for (const auto s : {RegistrationStatus::kPending, RegistrationStatus::kRegistered,
                       RegistrationStatus::kUnregistered}) {
    if (name == RegistrationStatusName(s)) {
      *status = s;
      return true;
    }
  }
  return false;
}

absl::Status ValidateKey(const core::TileKey& key) {
  if (static_cast<int>(key.layer) >= core::kLayerCount) {
    return absl::InvalidArgumentError(
        absl::StrCat("unknown tile layer ", static_cast<int>(key.layer)));
  }
  if (key.lod < 0 || key.lod >= core::kLodCount) {
    return absl::InvalidArgumentError(
        absl::StrCat("tile lod ", key.lod, " is outside 0..", core::kLodCount - 1));
  }
  return absl::OkStatus();
}

absl::Status ValidateLayerLod(core::Layer layer, int lod) {
  core::TileKey probe;
  probe.layer = layer;
  probe.lod = lod;
  return ValidateKey(probe);
}

absl::Status ValidateCommit(const VersionCommit& commit) {
  if (commit.map_name.empty()) return absl::InvalidArgumentError("commit names no map");
  if (commit.cause.empty()) return absl::InvalidArgumentError("commit has no cause");
  if (commit.scan_id < 0) return absl::InvalidArgumentError("commit scan id is negative");
  std::set<core::TileKey> keys;
  for (const TileWrite& tile : commit.put_tiles) {
    STORAGE_RETURN_IF_ERROR(ValidateTile(tile));
    if (!keys.insert(tile.key).second) return KeyTwice(tile.key);
  }
  for (const core::TileKey& key : commit.remove_tiles) {
    STORAGE_RETURN_IF_ERROR(ValidateKey(key));
    if (!keys.insert(key).second) return KeyTwice(key);
  }
  std::set<int64_t> scans;
  for (const ScanRegistration& registration : commit.registrations) {
    STORAGE_RETURN_IF_ERROR(ValidateRegistration(registration));
    if (!scans.insert(registration.scan_id).second) {
      return absl::InvalidArgumentError(
          absl::StrCat("scan ", registration.scan_id, " is registered twice in one commit"));
    }
  }
  return absl::OkStatus();
}

absl::Status CheckExpectedLatest(const VersionCommit& commit, core::Version latest) {
  if (commit.expected_latest == kLatestVersion || commit.expected_latest == latest) {
    return absl::OkStatus();
  }
  return absl::AbortedError(absl::StrCat("map '", commit.map_name, "' is at version ", latest,
                                         ", the commit expected ", commit.expected_latest,
                                         "; another writer committed"));
}

absl::Status RemovedTileMissing(const MapRecord& map, const core::TileKey& key,
                                core::Version latest) {
  return absl::FailedPreconditionError(absl::StrCat("cannot remove tile ", key.ToString(),
                                                    ": it is not in map '", map.name,
                                                    "' at version ", latest));
}

absl::StatusOr<core::Version> ResolveVersion(const std::string& map_name, core::Version version,
                                             const VersionBounds& bounds) {
  if (version == kLatestVersion) return bounds.latest;
  if (version < 0) {
    return absl::InvalidArgumentError(absl::StrCat("version ", version, " is negative"));
  }
  if (version > bounds.latest) {
    return absl::OutOfRangeError(absl::StrCat("version ", version, " of map '", map_name,
                                              "' does not exist (latest is ", bounds.latest, ")"));
  }
  if (version < bounds.oldest) {
    return absl::OutOfRangeError(absl::StrCat(
        "version ", version, " of map '", map_name,
        "' was folded by history compaction (oldest kept version is ", bounds.oldest, ")"));
  }
  return version;
}

absl::Status TileNotFound(const MapRecord& map, const core::TileKey& key, core::Version at) {
  return absl::NotFoundError(absl::StrCat("tile ", key.ToString(), " does not exist in map '",
                                          map.name, "' at version ", at));
}

absl::Status CheckCompactionTarget(const MapRecord& map, core::Version keep_from,
                                   const VersionBounds& bounds) {
  if (keep_from <= bounds.latest) return absl::OkStatus();
  return absl::OutOfRangeError(absl::StrCat("cannot keep history from version ", keep_from,
                                            " of map '", map.name, "': the latest is ",
                                            bounds.latest));
}

void TileAssembler::Add(int64_t part_index, core::Version valid_from, uint64_t content_hash,
                        TilePart part) {
  if (tile_.parts.empty()) {
    tile_.written_in = valid_from;
    tile_.content_hash = content_hash;
  }
  contiguous_ = contiguous_ && part_index == static_cast<int64_t>(tile_.parts.size());
  tile_.parts.push_back(std::move(part));
}

absl::StatusOr<TileData> TileAssembler::Finish() && {
  if (!contiguous_) {
    return absl::DataLossError(
        absl::StrCat("tile ", tile_.key.ToString(), " has missing or duplicate parts"));
  }
  if (TileContentHash(tile_.parts) != tile_.content_hash) {
    return absl::DataLossError(absl::StrCat("tile ", tile_.key.ToString(), " (version ",
                                            tile_.written_in,
                                            ") does not match its stored content hash"));
  }
  return std::move(tile_);
}

absl::Status ValidateModel(const ModelRecord& m) {
  for (const auto& [value, field] :
       {std::pair<const std::string&, const char*>{m.model_id, "model id"},
        std::pair<const std::string&, const char*>{m.class_name, "model class"}}) {
    if (value.empty() || value.size() > kMaxModelNameBytes) {
      return absl::InvalidArgumentError(
          absl::StrCat(field, " must have 1..", kMaxModelNameBytes, " bytes, got ", value.size()));
    }
  }
  if (m.mesh_format != "ply") {
    return absl::InvalidArgumentError(
        absl::StrCat("mesh format '", m.mesh_format, "' is not supported (ply)"));
  }
  if (m.mesh.empty() || m.vertices == 0 || m.triangles == 0) {
    return absl::InvalidArgumentError(absl::StrCat("model '", m.model_id, "' has no mesh"));
  }
  if (m.mesh.size() > kMaxModelMeshBytes) {
    return absl::ResourceExhaustedError(absl::StrCat("model '", m.model_id, "' mesh has ",
                                                     m.mesh.size(), " bytes, over the limit of ",
                                                     kMaxModelMeshBytes));
  }
  if (!m.size_m.allFinite() || (m.size_m.array() < 0).any()) {
    return absl::InvalidArgumentError(absl::StrCat("model '", m.model_id, "' has a bad size"));
  }
  return absl::OkStatus();
}

absl::Status ModelExists(const std::string& map_name, const std::string& model_id) {
  return absl::AlreadyExistsError(absl::StrCat("map '", map_name, "' already has a model '",
                                               model_id, "' (replace it explicitly)"));
}

absl::Status ModelNotFound(const std::string& map_name, const std::string& model_id) {
  return absl::NotFoundError(
      absl::StrCat("map '", map_name, "' has no uploaded model '", model_id, "'"));
}

absl::StatusOr<core::Version> HybridPassComplete(const HybridState& before,
                                                 core::Version source_version,
                                                 core::Version pass_version) {
  if (source_version >= pass_version || source_version < before.source_version) {
    return absl::FailedPreconditionError(
        absl::StrCat("hybrid pass over version ", source_version, " cannot commit version ",
                     pass_version, " (the last pass covered version ", before.source_version, ")"));
  }
  // The pass's commit is complete when nothing else was committed since its source version.
  return pass_version == source_version + 1 ? pass_version : before.hybrid_version;
}

absl::Status CheckHybridCovered(const std::string& map_name, const HybridState& before,
                                core::Version source_version) {
  if (source_version < before.source_version || source_version > before.latest_version) {
    return absl::FailedPreconditionError(
        absl::StrCat("map '", map_name, "': hybrid coverage of version ", source_version,
                     " is outside the last pass's ", before.source_version, " .. latest ",
                     before.latest_version));
  }
  return absl::OkStatus();
}

absl::StatusOr<int64_t> NextRebuildRequestNs(const std::string& map_name,
                                             const HybridState& before) {
  if (before.latest_version == 0) {
    return absl::FailedPreconditionError(absl::StrCat(
        "map '", map_name, "' has no version yet: there is nothing to build hybrid layers from"));
  }
  return std::max(NowNs(), before.rebuild_requested_ns + 1);
}

absl::Status ValidateToken(const AccessTokenRecord& t) {
  if (t.token_id.empty() || t.token_id.size() > kMaxTokenIdBytes) {
    return absl::InvalidArgumentError(absl::StrCat("token id must have 1..", kMaxTokenIdBytes,
                                                   " bytes, got ", t.token_id.size()));
  }
  if (t.secret_sha256.size() != kSha256Bytes) {
    return absl::InvalidArgumentError(absl::StrCat("token hash must have ", kSha256Bytes,
                                                   " bytes, got ", t.secret_sha256.size()));
  }
  if (t.role != "robot" && t.role != "operator" && t.role != "admin") {
    return absl::InvalidArgumentError(
        absl::StrCat("token role '", t.role, "' is not robot, operator or admin"));
  }
  for (const std::string& map : t.maps) {
    if (map.empty() || map.find(',') != std::string::npos) {
      return absl::InvalidArgumentError(absl::StrCat("token map '", map, "' is empty or has ','"));
    }
  }
  return absl::OkStatus();
}

absl::Status TokenExists(const std::string& token_id) {
  return absl::AlreadyExistsError(absl::StrCat("access token '", token_id, "' already exists"));
}

absl::Status TokenNotFound(const std::string& token_id) {
  return absl::NotFoundError(absl::StrCat("no access token '", token_id, "'"));
}

}  // namespace hybridmap::storage::internal
