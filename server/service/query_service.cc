#include "server/service/query_service.h"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <optional>
#include <string>
#include <tuple>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/string_view.h"
#include "core/tile_key.h"
#include "proto/wire.h"
#include "server/service/scan_intake.h"
#include "server/service/status.h"
#include "storage/map_store.h"

namespace hybridmap::service {
namespace {

// The layer a request with an empty `layer` asks for.
constexpr char kDefaultLayer[] = "points";

// --- Pure argument checks (no I/O) ------------------------------------------------------------

// Empty: the default layer. INVALID_ARGUMENT naming `field` for an unknown name.
absl::StatusOr<core::Layer> ParseLayerArg(const std::string& name, absl::string_view field) {
  core::Layer layer = core::Layer::kPoints;
  if (!core::ParseLayer(name.empty() ? std::string(kDefaultLayer) : name, &layer)) {
    std::string known;
    for (int i = 0; i < core::kLayerCount; ++i) {
      absl::StrAppend(&known, i == 0 ? "" : ", ", core::LayerName(static_cast<core::Layer>(i)));
    }
    return absl::InvalidArgumentError(
        absl::StrCat(field, " \"", name, "\" is not a known layer (", known, ")"));
  }
  return layer;
}

absl::Status CheckLod(uint32_t lod, absl::string_view field) {
  if (lod >= static_cast<uint32_t>(core::kLodCount)) {
    return absl::InvalidArgumentError(
        absl::StrCat(field, " ", lod, " is out of range 0..", core::kLodCount - 1));
  }
  return absl::OkStatus();
}

absl::Status CheckVersionArg(int64_t version) {
  if (version < 0) {
    return absl::InvalidArgumentError(
        absl::StrCat("version ", version, " is negative (0 asks for the latest version)"));
  }
  return absl::OkStatus();
}

// Checks a box in metres: both corners present, finite, min <= max on every axis.
absl::Status CheckBox(const v1::BoundingBox& box) {
  if (!box.has_min() || !box.has_max()) {
    return absl::InvalidArgumentError(
        absl::StrCat("bbox.", box.has_min() ? "max" : "min", " is missing"));
  }
  const double min[3] = {box.min().x(), box.min().y(), box.min().z()};
  const double max[3] = {box.max().x(), box.max().y(), box.max().z()};
  constexpr const char* kAxes[3] = {"x", "y", "z"};
  for (int a = 0; a < 3; ++a) {
    if (!std::isfinite(min[a]) || !std::isfinite(max[a])) {
      return absl::InvalidArgumentError(absl::StrCat(
          "bbox.", std::isfinite(min[a]) ? "max." : "min.", kAxes[a], " is not finite"));
    }
    if (min[a] > max[a]) {
      return absl::InvalidArgumentError(absl::StrCat("bbox is inverted: min.", kAxes[a], " ",
                                                     min[a], " > max.", kAxes[a], " ", max[a]));
    }
  }
  return absl::OkStatus();
}

// floor(v / edge) clamped to int32 (a box reaching beyond the index range covers its ends).
int32_t TileIndex(double v, double edge) {
  const double index = std::floor(v / edge);
  if (index <= static_cast<double>(std::numeric_limits<int32_t>::min())) {
    return std::numeric_limits<int32_t>::min();
  }
  if (index >= static_cast<double>(std::numeric_limits<int32_t>::max())) {
    return std::numeric_limits<int32_t>::max();
  }
  return static_cast<int32_t>(index);
}

// The tiles a checked box (CheckBox) touches: tile i covers [i·edge, (i+1)·edge), and a box is
// closed, so a box whose max lies on a tile boundary also selects the tile starting there.
storage::TileBox ToTileBox(const v1::BoundingBox& box, double tile_edge_m) {
  storage::TileBox tiles;
  tiles.min_ix = TileIndex(box.min().x(), tile_edge_m);
  tiles.min_iy = TileIndex(box.min().y(), tile_edge_m);
  tiles.min_iz = TileIndex(box.min().z(), tile_edge_m);
  tiles.max_ix = TileIndex(box.max().x(), tile_edge_m);
  tiles.max_iy = TileIndex(box.max().y(), tile_edge_m);
  tiles.max_iz = TileIndex(box.max().z(), tile_edge_m);
  return tiles;
}

// The version a request is answered at, resolved once per call: 0 = the latest; otherwise it
// must lie in [oldest kept, latest]. OUT_OF_RANGE naming `version` when it does not.
absl::StatusOr<core::Version> ResolveVersion(int64_t requested, core::Version latest,
                                             core::Version oldest, const std::string& map) {
  if (requested == 0) return latest;
  if (requested > latest) {
    return absl::OutOfRangeError(absl::StrCat("version ", requested,
                                              " is above the latest committed version ", latest,
                                              " of map \"", map, "\""));
  }
  if (requested < oldest) {
    return absl::OutOfRangeError(
        absl::StrCat("version ", requested, " of map \"", map,
                     "\" was folded by history compaction (oldest kept version is ", oldest, ")"));
  }
  return requested;
}

// --- Store access ---------------------------------------------------------------------------

// Reads the map's latest and oldest versions and resolves `requested` against them.
// NOT_FOUND for an unknown map.
absl::StatusOr<core::Version> ResolveMapVersion(storage::MapStore& store, const std::string& map,
                                                int64_t requested) {
  absl::StatusOr<core::Version> latest = store.LatestVersion(map);
  if (!latest.ok()) return latest.status();
  absl::StatusOr<core::Version> oldest = store.OldestVersion(map);
  if (!oldest.ok()) return oldest.status();
  return ResolveVersion(requested, *latest, *oldest, map);
}

// --- Wire conversion ------------------------------------------------------------------------

// An empty key.layer means the default layer, as in ListTiles.
absl::StatusOr<core::TileKey> TileKeyFromProto(const v1::TileKey& proto) {
  if (!proto.layer().empty()) return wire::FromProto(proto, "key");
  v1::TileKey with_layer = proto;
  with_layer.set_layer(kDefaultLayer);
  return wire::FromProto(with_layer, "key");
}

void TileInfoToProto(const storage::TileInfo& tile, v1::TileInfo* out) {
  wire::ToProto(tile.key, out->mutable_key());
  out->set_written_in_version(tile.written_in);
  out->set_parts(tile.part_count);
  out->set_bytes(tile.payload_bytes);
  out->set_point_count(tile.point_count);
  out->set_content_hash(tile.content_hash);
}

v1::ScanState ToProto(storage::RegistrationStatus status) {
  switch (status) {
    case storage::RegistrationStatus::kRegistered:
      return v1::SCAN_STATE_REGISTERED;
    case storage::RegistrationStatus::kUnregistered:
      return v1::SCAN_STATE_UNREGISTERED;
    case storage::RegistrationStatus::kPending:
      break;
  }
  return v1::SCAN_STATE_RECEIVED;
}

void RegistrationToProto(const storage::RegistrationRecord& r, v1::TrajectoryPose* out) {
  out->set_session_id(r.session_name);
  out->set_robot_id(r.robot_name);
  out->set_seq(r.seq);
  out->set_stamp_ns(r.stamp_ns);
  out->set_state(ToProto(r.status));
  wire::ToProto(r.guess, out->mutable_odom_pose());
  wire::ToProto(r.corrected, out->mutable_pose());
  v1::RegistrationQuality* quality = out->mutable_quality();
  quality->set_fitness_rmse_m(r.fitness);
  quality->set_iterations(r.iterations);
  quality->set_converged(r.status == storage::RegistrationStatus::kRegistered);
  const core::Pose correction = r.guess.Inverse() * r.corrected;
  quality->set_correction_m(correction.translation.norm());
  quality->set_correction_rad(Eigen::AngleAxisd(correction.rotation).angle());
  out->set_version(r.status == storage::RegistrationStatus::kPending ? 0 : r.version);
}

// A stored scan without a result at the answered version: RECEIVED, pose = odometry.
void PendingToProto(const storage::ScanRecord& scan, v1::TrajectoryPose* out) {
  out->set_session_id(scan.session_name);
  out->set_robot_id(scan.robot_name);
  out->set_seq(scan.seq);
  out->set_stamp_ns(scan.stamp_ns);
  out->set_state(v1::SCAN_STATE_RECEIVED);
  wire::ToProto(scan.odom_pose, out->mutable_odom_pose());
  wire::ToProto(scan.odom_pose, out->mutable_pose());
  out->set_version(0);
}

}  // namespace

grpc::Status QueryService::ListTiles(grpc::ServerContext* /*context*/,
                                     const v1::ListTilesRequest* request,
                                     v1::ListTilesResponse* response) {
  if (absl::Status s = ValidateName(request->map_id(), "map_id"); !s.ok()) return ToGrpcStatus(s);
  absl::StatusOr<core::Layer> layer = ParseLayerArg(request->layer(), "layer");
  if (!layer.ok()) return ToGrpcStatus(layer.status());
  if (absl::Status s = CheckLod(request->lod(), "lod"); !s.ok()) return ToGrpcStatus(s);
  if (request->has_bbox()) {
    if (absl::Status s = CheckBox(request->bbox()); !s.ok()) return ToGrpcStatus(s);
  }
  if (absl::Status s = CheckVersionArg(request->version()); !s.ok()) return ToGrpcStatus(s);

  absl::StatusOr<storage::MapRecord> map = context_.reader->GetMap(request->map_id());
  if (!map.ok()) return ToGrpcStatus(map.status());
  absl::StatusOr<core::Version> version =
      ResolveMapVersion(*context_.reader, map->name, request->version());
  if (!version.ok()) return ToGrpcStatus(version.status());
  std::optional<storage::TileBox> box;
  if (request->has_bbox()) box = ToTileBox(request->bbox(), map->settings.tile_edge_m);
  absl::StatusOr<std::vector<storage::TileInfo>> tiles = context_.reader->ListTiles(
      map->name, *layer, static_cast<int>(request->lod()), *version, box);
  if (!tiles.ok()) return ToGrpcStatus(tiles.status());

  response->set_map_id(map->name);
  response->set_version(*version);
  response->set_tile_edge_m(map->settings.tile_edge_m);
  response->set_voxel_leaf_m(map->settings.voxel_leaf_m);
  for (const storage::TileInfo& tile : *tiles) TileInfoToProto(tile, response->add_tiles());
  return grpc::Status::OK;
}

grpc::Status QueryService::GetTile(grpc::ServerContext* context, const v1::GetTileRequest* request,
                                   grpc::ServerWriter<v1::TilePart>* writer) {
  if (absl::Status s = ValidateName(request->map_id(), "map_id"); !s.ok()) return ToGrpcStatus(s);
  if (!request->has_key()) {
    return ToGrpcStatus(absl::InvalidArgumentError("key is missing"));
  }
  absl::StatusOr<core::TileKey> key = TileKeyFromProto(request->key());
  if (!key.ok()) return ToGrpcStatus(key.status());
  if (absl::Status s = CheckVersionArg(request->version()); !s.ok()) return ToGrpcStatus(s);

  absl::StatusOr<core::Version> version =
      ResolveMapVersion(*context_.reader, request->map_id(), request->version());
  if (!version.ok()) return ToGrpcStatus(version.status());
  absl::StatusOr<storage::TileData> tile =
      context_.reader->GetTile(request->map_id(), *key, *version);
  if (!tile.ok()) {
    if (tile.status().code() == absl::StatusCode::kNotFound) {
      return ToGrpcStatus(
          absl::NotFoundError(absl::StrCat("tile ", key->ToString(), " does not exist at version ",
                                           *version, " of map \"", request->map_id(), "\"")));
    }
    return ToGrpcStatus(tile.status());
  }

  const uint32_t part_count = static_cast<uint32_t>(tile->parts.size());
  for (uint32_t i = 0; i < part_count; ++i) {
    if (context->IsCancelled()) return grpc::Status(grpc::StatusCode::CANCELLED, "cancelled");
    const storage::TilePart& part = tile->parts[i];
    v1::TilePart message;
    wire::ToProto(tile->key, message.mutable_key());
    message.set_version(*version);
    message.set_written_in_version(tile->written_in);
    message.set_content_hash(tile->content_hash);
    message.set_part_index(i);
    message.set_part_count(part_count);
    message.mutable_encoding()->set_codec(part.codec);
    message.mutable_encoding()->set_codec_version(part.codec_version);
    message.mutable_encoding()->set_point_count(part.point_count);
    message.set_data(part.payload);
    if (!writer->Write(message)) {
      return grpc::Status(grpc::StatusCode::CANCELLED, "client went away");
    }
  }
  return grpc::Status::OK;
}

grpc::Status QueryService::GetTrajectory(grpc::ServerContext* /*context*/,
                                         const v1::GetTrajectoryRequest* request,
                                         v1::Trajectory* response) {
  if (absl::Status s = ValidateName(request->map_id(), "map_id"); !s.ok()) return ToGrpcStatus(s);
  if (!request->session_id().empty()) {
    if (absl::Status s = ValidateSessionId(request->session_id(), "session_id"); !s.ok()) {
      return ToGrpcStatus(s);
    }
  }
  if (!request->robot_id().empty()) {
    if (absl::Status s = ValidateName(request->robot_id(), "robot_id"); !s.ok()) {
      return ToGrpcStatus(s);
    }
  }
  if (absl::Status s = CheckVersionArg(request->version()); !s.ok()) return ToGrpcStatus(s);

  absl::StatusOr<core::Version> version =
      ResolveMapVersion(*context_.reader, request->map_id(), request->version());
  if (!version.ok()) return ToGrpcStatus(version.status());
  // Results first, then the scans: a scan registered in between is listed as pending, which it
  // was at `version`.
  absl::StatusOr<std::vector<storage::RegistrationRecord>> results =
      context_.reader->GetRegistrations(request->map_id(), request->session_id(), *version);
  if (!results.ok()) return ToGrpcStatus(results.status());
  absl::StatusOr<std::vector<storage::ScanRecord>> scans =
      context_.reader->ListScans(request->map_id(), request->session_id(), /*with_payload=*/false);
  if (!scans.ok()) return ToGrpcStatus(scans.status());

  std::vector<std::tuple<std::string, uint64_t>> with_result;
  with_result.reserve(results->size());
  for (const storage::RegistrationRecord& r : *results) {
    if (!request->robot_id().empty() && r.robot_name != request->robot_id()) continue;
    if (r.status == storage::RegistrationStatus::kPending) continue;
    with_result.emplace_back(r.session_name, r.seq);
    RegistrationToProto(r, response->add_poses());
  }
  std::sort(with_result.begin(), with_result.end());
  for (const storage::ScanRecord& scan : *scans) {
    if (!request->robot_id().empty() && scan.robot_name != request->robot_id()) continue;
    if (std::binary_search(with_result.begin(), with_result.end(),
                           std::make_tuple(scan.session_name, scan.seq))) {
      continue;
    }
    PendingToProto(scan, response->add_poses());
  }
  auto* poses = response->mutable_poses();
  std::sort(poses->begin(), poses->end(),
            [](const v1::TrajectoryPose& a, const v1::TrajectoryPose& b) {
              if (a.session_id() != b.session_id()) return a.session_id() < b.session_id();
              return a.seq() < b.seq();
            });
  response->set_map_id(request->map_id());
  response->set_version(*version);
  return grpc::Status::OK;
}

}  // namespace hybridmap::service
