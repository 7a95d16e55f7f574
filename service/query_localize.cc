// Query.Localize: one scan's pose in the map at a version, by global search in the plane
// (engine/localizer.h for the projections, mapping/geometry/global_search.h for the search).
#include <chrono>
#include <cmath>
#include <memory>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "absl/status/status.h"
#include "absl/strings/str_cat.h"
#include "core/draco_codec.h"
#include "engine/localizer.h"
#include "proto/wire.h"
#include "service/conversion.h"
#include "service/query_service.h"
#include "service/scan_intake.h"
#include "service/status.h"

namespace hybridmap::service {
namespace {

// The guess's window reaches this many sigmas.
constexpr double kWindowSigmas = 3.0;

// What a request asks, checked: the scan's structure in its base frame and the window.
struct LocalizeInput {
  std::vector<Eigen::Vector2f> points;
  std::optional<core::Pose> guess;
  std::optional<mapping::GlobalSearchWindow> window;
};

absl::Status CheckGuess(const v1::LocalizeRequest& request, LocalizeInput* input) {
  if (!request.has_guess()) return absl::OkStatus();
  absl::StatusOr<core::Pose> guess = PoseFromProto(request.guess(), true, "guess");
  if (!guess.ok()) return guess.status();
  for (const auto& [value, name] : {std::pair{request.sigma_xy_m(), "sigma_xy_m"},
                                    std::pair{request.sigma_yaw_rad(), "sigma_yaw_rad"}}) {
    if (!std::isfinite(value) || value <= 0.0) {
      return absl::InvalidArgumentError(
          absl::StrCat(name, " ", value, " must be a positive number with a guess"));
    }
  }
  input->guess = *guess;
  input->window = mapping::GlobalSearchWindow{mapping::ToPlanarPose(*guess),
                                              kWindowSigmas * request.sigma_xy_m(),
                                              kWindowSigmas * request.sigma_yaw_rad()};
  return absl::OkStatus();
}

absl::StatusOr<LocalizeInput> ParseLocalizeRequest(const v1::LocalizeRequest& request,
                                                   const engine::IngestLimits& limits,
                                                   const engine::LocalizerOptions& options) {
  if (!v1::SensorKind_IsValid(request.sensor_kind())) {
    return absl::InvalidArgumentError(
        absl::StrCat("sensor_kind ", request.sensor_kind(), " is not a known SensorKind"));
  }
  absl::StatusOr<core::Pose> extrinsic =
      PoseFromProto(request.extrinsic(), request.has_extrinsic(), "extrinsic");
  if (!extrinsic.ok()) return extrinsic.status();
  LocalizeInput input;
  if (absl::Status s = CheckGuess(request, &input); !s.ok()) return s;
  if (absl::Status s = ValidateEncoding(request.encoding(), "encoding", limits); !s.ok()) return s;
  absl::StatusOr<core::PointCloud> cloud =
      DecodePayload(request.data(), request.encoding(), "encoding", "data", limits);
  if (!cloud.ok()) return cloud.status();
  const bool planar = request.sensor_kind() == v1::SENSOR_KIND_LIDAR_2D_PLANAR;
  input.points = engine::ProjectScan(*cloud, *extrinsic, planar, options);
  if (input.points.empty()) {
    return absl::InvalidArgumentError(absl::StrCat(
        "data: none of the scan's ", cloud->size(), " points lies in the structure band ",
        options.min_height_m, "..", options.max_height_m, " m above the base (extrinsic ",
        request.has_extrinsic() ? "given" : "absent: identity", ")"));
  }
  return input;
}

double MsSince(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
}

void FillLocalizeResponse(const std::string& map, core::Version version,
                          const mapping::GlobalMatch& match, const mapping::PlanarPose& pose,
                          const LocalizeInput& input, v1::LocalizeResponse* response) {
  const core::Pose* guess = input.guess ? &*input.guess : nullptr;
  response->set_map_id(map);
  response->set_version(version);
  wire::ToProto(mapping::ToMapPose(pose, guess), response->mutable_pose());
  response->set_score(match.score);
  response->set_runner_up_score(match.runner_up_score);
  wire::ToProto(mapping::ToMapPose(match.runner_up, guess), response->mutable_runner_up());
  response->set_unique(match.unique);
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) response->add_covariance(match.covariance(r, c));
  }
  response->set_known_fraction(match.known_fraction);
  response->set_points_used(static_cast<uint32_t>(match.points_used));
  response->set_nodes_scored(static_cast<uint64_t>(match.nodes_scored));
  response->set_angular_step_rad(match.angular_step_rad);
  response->set_truncated(match.truncated);
}

}  // namespace

absl::StatusOr<std::shared_ptr<const mapping::GlobalGrid>> QueryService::LocalizeGrid(
    grpc::ServerContextBase* context, const MapAt& at, bool* built) {
  *built = false;
  absl::StatusOr<std::vector<storage::TileInfo>> tiles =
      ListLayers(at, {core::Layer::kPoints}, 0, nullptr);
  if (!tiles.ok()) return tiles.status();
  std::vector<engine::PointsTile> content;
  content.reserve(tiles->size());
  for (const storage::TileInfo& t : *tiles) {
    content.push_back({t.key.ix, t.key.iy, t.key.iz, t.content_hash});
  }
  const uint64_t key = engine::PointsContentKey(content);
  if (std::shared_ptr<const mapping::GlobalGrid> grid = grids_.Get(at.map.name, key)) {
    return grid;
  }
  engine::MapProjection projection;
  const core::DracoDecodeLimits limits;
  absl::Status points = VisitParts(
      context, at, *tiles,
      [&](const storage::TileInfo& info, const storage::TilePart& part) -> absl::Status {
        absl::StatusOr<core::PointCloud> cloud = core::DecodeDraco(part.payload, limits);
        if (!cloud.ok()) {
          return absl::DataLossError(absl::StrCat("tile ", info.key.ToString(),
                                                  " does not decode: ", cloud.status().message()));
        }
        projection.Add(*cloud, localizer_);
        return absl::OkStatus();
      });
  if (!points.ok()) return points;
  auto grid = std::make_shared<const mapping::GlobalGrid>(projection.structure, projection.seen,
                                                          localizer_.search);
  grids_.Put(at.map.name, key, grid);
  *built = true;
  return grid;
}

grpc::Status QueryService::LocalizeNow(grpc::ServerContextBase* context,
                                       const v1::LocalizeRequest* request,
                                       v1::LocalizeResponse* response) {
  if (absl::Status s = engine::ValidateName(request->map_id(), "map_id"); !s.ok())
    return ToGrpcStatus(s);
  absl::StatusOr<LocalizeInput> input = ParseLocalizeRequest(*request, context_.limits, localizer_);
  if (!input.ok()) return ToGrpcStatus(input.status());
  absl::StatusOr<MapAt> at = ResolveMap(request->map_id(), request->version());
  if (!at.ok()) return ToGrpcStatus(at.status());
  const auto t0 = std::chrono::steady_clock::now();
  bool built = false;
  absl::StatusOr<std::shared_ptr<const mapping::GlobalGrid>> grid =
      LocalizeGrid(context, *at, &built);
  if (!grid.ok()) return ToGrpcStatus(grid.status());
  if ((*grid)->empty()) {
    return ToGrpcStatus(absl::FailedPreconditionError(
        absl::StrCat("map \"", at->map.name, "\" has no vertical structure at version ",
                     at->version, " (no LOD 0 points ", localizer_.min_height_m, "..",
                     localizer_.max_height_m, " m above the floor yet)")));
  }
  const double grid_ms = MsSince(t0);
  const auto t1 = std::chrono::steady_clock::now();
  absl::StatusOr<mapping::GlobalMatch> match =
      mapping::GlobalSearch(**grid, input->points, localizer_.search, input->window);
  if (!match.ok()) return ToGrpcStatus(match.status());
  mapping::PlanarPose pose = match->pose;
  if (match->score > 0.0) {
    absl::StatusOr<mapping::PlanarPose> refined = mapping::RefineGlobalPose(
        **grid, input->points, localizer_.search, match->pose, match->angular_step_rad);
    if (!refined.ok()) return ToGrpcStatus(refined.status());
    pose = *refined;
  }
  FillLocalizeResponse(at->map.name, at->version, *match, pose, *input, response);
  response->set_grid_built(built);
  response->set_grid_ms(grid_ms);
  response->set_search_ms(MsSince(t1));
  return grpc::Status::OK;
}

grpc::Status QueryService::Localize(grpc::ServerContext* context,
                                    const v1::LocalizeRequest* request,
                                    v1::LocalizeResponse* response) {
  if (absl::Status s = Allowed(*context, "/hybridmap.v1.Query/Localize", request->map_id());
      !s.ok())
    return ToGrpcStatus(s);
  return lane_->Run(context, [&] { return LocalizeNow(context, request, response); });
}

}  // namespace hybridmap::service
