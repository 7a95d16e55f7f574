// Query.GetOccupancyGrid: the points layer at one version, flattened to a 2D grid
// (engine/occupancy_grid.h has the rule).
#include <algorithm>
#include <cmath>
#include <limits>
#include <map>
#include <string>
#include <utility>
#include <vector>

#include "absl/status/status.h"
#include "absl/strings/str_cat.h"
#include "core/draco_codec.h"
#include "engine/occupancy_grid.h"
#include "proto/wire.h"
#include "service/answer_pages.h"
#include "service/lane_reactor.h"
#include "service/query_args.h"
#include "service/query_service.h"
#include "service/refused_reactor.h"
#include "service/scan_intake.h"
#include "service/status.h"

namespace hybridmap::service {
namespace {

absl::Status CheckGridRequest(const v1::GetOccupancyGridRequest& request) {
  if (!request.has_bbox()) return absl::InvalidArgumentError("bbox is missing");
  if (absl::Status s = CheckBox(request.bbox()); !s.ok()) return s;
  if (!std::isfinite(request.resolution_m()) || request.resolution_m() <= 0.0) {
    return absl::InvalidArgumentError(
        absl::StrCat("resolution_m ", request.resolution_m(), " must be a positive number"));
  }
  if (!std::isfinite(request.min_z()) || !std::isfinite(request.max_z()) ||
      request.min_z() > request.max_z()) {
    return absl::InvalidArgumentError(absl::StrCat(
        "z range ", request.min_z(), "..", request.max_z(), " is not finite or min_z > max_z"));
  }
  if (!std::isfinite(request.max_range_m()) || request.max_range_m() < 0.0 ||
      request.max_range_m() > kMaxGridRangeM) {
    return absl::InvalidArgumentError(absl::StrCat("max_range_m ", request.max_range_m(),
                                                   " is outside 0..", kMaxGridRangeM,
                                                   " (0: default ", kDefaultGridRangeM, ")"));
  }
  const double cells_x =
      std::ceil((request.bbox().max().x() - request.bbox().min().x()) / request.resolution_m());
  const double cells_y =
      std::ceil((request.bbox().max().y() - request.bbox().min().y()) / request.resolution_m());
  if (std::max(cells_x, 1.0) * std::max(cells_y, 1.0) > static_cast<double>(kMaxGridCells)) {
    return absl::ResourceExhaustedError(
        absl::StrCat("a grid of ", cells_x, " x ", cells_y, " cells is above the limit of ",
                     kMaxGridCells, " cells; use a coarser resolution_m or a smaller bbox"));
  }
  return absl::OkStatus();
}

// The coarsest points LOD whose voxel is still at most the grid resolution.
int LodFor(double resolution_m, double voxel_leaf_m) {
  int lod = 0;
  double leaf = voxel_leaf_m * core::kLodLeafFactor;
  while (lod + 1 < core::kLodCount && leaf <= resolution_m) {
    ++lod;
    leaf *= core::kLodLeafFactor;
  }
  return lod;
}

// The tiles' box of a request without a z band reaches this far below and above (metres).
constexpr double kUnboundedZM = 1e12;

// min_z = max_z = 0: every height.
bool AllHeights(const v1::GetOccupancyGridRequest& request) {
  return request.min_z() == 0.0 && request.max_z() == 0.0;
}

engine::GridSpec GridSpecFor(const v1::GetOccupancyGridRequest& request) {
  engine::GridSpec spec;
  spec.resolution_m = request.resolution_m();
  spec.origin_x = request.bbox().min().x();
  spec.origin_y = request.bbox().min().y();
  spec.width = static_cast<uint32_t>(
      std::max(1.0, std::ceil((request.bbox().max().x() - spec.origin_x) / spec.resolution_m)));
  spec.height = static_cast<uint32_t>(
      std::max(1.0, std::ceil((request.bbox().max().y() - spec.origin_y) / spec.resolution_m)));
  const bool all_z = AllHeights(request);
  spec.min_z = all_z ? -std::numeric_limits<double>::infinity() : request.min_z();
  spec.max_z = all_z ? std::numeric_limits<double>::infinity() : request.max_z();
  spec.max_range_m = request.max_range_m() > 0.0 ? request.max_range_m() : kDefaultGridRangeM;
  return spec;
}

// The sensor positions in the grid: registered scans, pose ∘ extrinsic.
std::vector<Eigen::Vector3d> SensorPositions(
    const std::vector<storage::RegistrationRecord>& results,
    const std::vector<storage::ScanRecord>& scans, const engine::OccupancyGridBuilder& grid) {
  std::map<int64_t, core::Pose> extrinsics;
  for (const storage::ScanRecord& scan : scans) extrinsics[scan.id] = scan.extrinsic;
  std::vector<Eigen::Vector3d> sensors;
  for (const storage::RegistrationRecord& r : results) {
    if (r.status != storage::RegistrationStatus::kRegistered) continue;
    const auto it = extrinsics.find(r.scan_id);
    const core::Pose sensor = it != extrinsics.end() ? r.corrected * it->second : r.corrected;
    if (grid.Contains(sensor.translation.x(), sensor.translation.y())) {
      sensors.push_back(sensor.translation);
    }
  }
  return sensors;
}

// RESOURCE_EXHAUSTED when casting rays from `sensors` positions would visit too many cells.
absl::Status CheckRayWork(const engine::OccupancyGridBuilder& grid, size_t sensors) {
  const double work = grid.RayCellsPerPosition() * static_cast<double>(sensors);
  if (work > kMaxGridRayCells) {
    return absl::ResourceExhaustedError(
        absl::StrCat("casting rays from ", sensors, " sensor positions would visit about ", work,
                     " cells, above the limit of ", kMaxGridRayCells,
                     "; use a coarser resolution_m, a smaller max_range_m or a smaller bbox"));
  }
  return absl::OkStatus();
}

void FillGridResponse(const std::string& map_name, core::Version version,
                      const engine::GridSpec& spec, bool all_z, int lod,
                      const engine::OccupancyGridBuilder& grid, uint32_t poses,
                      v1::OccupancyGrid* response) {
  response->set_map_id(map_name);
  response->set_version(version);
  response->set_resolution_m(spec.resolution_m);
  response->set_width(spec.width);
  response->set_height(spec.height);
  response->mutable_origin()->set_x(spec.origin_x);
  response->mutable_origin()->set_y(spec.origin_y);
  response->mutable_origin()->set_z(all_z ? 0.0 : spec.min_z);
  response->set_cells(reinterpret_cast<const char*>(grid.cells().data()), grid.cells().size());
  response->set_lod(static_cast<uint32_t>(lod));
  response->set_occupied(grid.occupied());
  response->set_free(grid.free());
  response->set_poses(poses);
}

}  // namespace

grpc::Status QueryService::GetOccupancyGridNow(grpc::ServerContextBase* context,
                                               const v1::GetOccupancyGridRequest* request,
                                               v1::OccupancyGrid* response, bool one_message) {
  if (absl::Status s = engine::ValidateName(request->map_id(), "map_id"); !s.ok())
    return ToGrpcStatus(s);
  if (absl::Status s = CheckGridRequest(*request); !s.ok()) return ToGrpcStatus(s);
  const engine::GridSpec spec = GridSpecFor(*request);
  const uint64_t cells = uint64_t{spec.width} * spec.height;
  if (one_message && cells > engine::kMaxMessageBytes) {
    return ToGrpcStatus(absl::ResourceExhaustedError(absl::StrCat(
        "a grid of ", spec.width, " x ", spec.height, " cells is ", cells, " bytes, above the ",
        engine::kMaxMessageBytes >> 20, " MiB message limit; ", kGridStreamHint)));
  }
  absl::StatusOr<MapAt> at = ResolveMap(request->map_id(), request->version());
  if (!at.ok()) return ToGrpcStatus(at.status());

  const bool all_z = AllHeights(*request);
  const int lod = LodFor(spec.resolution_m, at->map.settings.voxel_leaf_m);

  // Points: the tiles over the grid and the z band.
  v1::BoundingBox tiles_box = request->bbox();
  tiles_box.mutable_min()->set_z(all_z ? -kUnboundedZM : spec.min_z);
  tiles_box.mutable_max()->set_z(all_z ? kUnboundedZM : spec.max_z);
  absl::StatusOr<std::vector<storage::TileInfo>> tiles =
      ListLayers(*at, {core::Layer::kPoints}, lod, &tiles_box);
  if (!tiles.ok()) return ToGrpcStatus(tiles.status());
  engine::OccupancyGridBuilder grid(spec);
  core::DracoDecodeLimits limits;
  absl::Status points = VisitParts(
      context, *at, *tiles,
      [&](const storage::TileInfo& info, const storage::TilePart& part) -> absl::Status {
        absl::StatusOr<core::PointCloud> cloud = core::DecodeDraco(part.payload, limits);
        if (!cloud.ok()) {
          return absl::DataLossError(absl::StrCat("tile ", info.key.ToString(),
                                                  " does not decode: ", cloud.status().message()));
        }
        for (const Eigen::Vector3f& p : cloud->points) grid.AddPoint(p);
        return absl::OkStatus();
      });
  if (!points.ok()) return ToGrpcStatus(points);

  absl::StatusOr<std::vector<storage::RegistrationRecord>> results;
  absl::StatusOr<std::vector<storage::ScanRecord>> scans;
  {
    engine::QueryReaderPool::Lease store = pool_->Acquire();
    results = store->GetRegistrations(at->map.name, "", at->version);
    if (results.ok()) scans = store->ListScans(at->map.name, "", /*with_payload=*/false);
  }
  if (!results.ok()) return ToGrpcStatus(results.status());
  if (!scans.ok()) return ToGrpcStatus(scans.status());
  const std::vector<Eigen::Vector3d> sensors = SensorPositions(*results, *scans, grid);
  if (absl::Status s = CheckRayWork(grid, sensors.size()); !s.ok()) return ToGrpcStatus(s);
  for (const Eigen::Vector3d& sensor : sensors) {
    if (context->IsCancelled()) return grpc::Status(grpc::StatusCode::CANCELLED, "cancelled");
    grid.CastFrom(sensor);
  }

  FillGridResponse(at->map.name, at->version, spec, all_z, lod, grid,
                   static_cast<uint32_t>(sensors.size()), response);
  return grpc::Status::OK;
}

// GetOccupancyGridStream: the grid computed whole on the first step, then its cells in pieces of
// at most kPageBytes, each message with the whole header and its cells_offset.
class QueryService::GridSource final : public MessageSource<v1::OccupancyGrid> {
 public:
  GridSource(QueryService* service, grpc::CallbackServerContext* context,
             const v1::GetOccupancyGridRequest& request)
      : service_(*service), context_(context), request_(request) {}

  absl::StatusOr<bool> Next(v1::OccupancyGrid* out, bool* last) override {
    if (!computed_) {
      const grpc::Status s =
          service_.GetOccupancyGridNow(context_, &request_, &header_, /*one_message=*/false);
      if (!s.ok()) return FromGrpcStatus(s);
      cells_ = std::move(*header_.mutable_cells());
      header_.clear_cells();
      computed_ = true;
    }
    if (offset_ >= cells_.size()) return false;
    *out = header_;
    const size_t n = std::min(kPageBytes, cells_.size() - offset_);
    out->set_cells_offset(offset_);
    out->set_cells(cells_.substr(offset_, n));
    offset_ += n;
    *last = offset_ >= cells_.size();
    return true;
  }

 private:
  QueryService& service_;
  grpc::CallbackServerContext* const context_;
  const v1::GetOccupancyGridRequest request_;
  bool computed_ = false;
  v1::OccupancyGrid header_;  // the answer without its cells
  std::string cells_;
  size_t offset_ = 0;  // of the next piece
};

grpc::ServerWriteReactor<v1::OccupancyGrid>* QueryService::GetOccupancyGridStream(
    grpc::CallbackServerContext* context, const v1::GetOccupancyGridRequest* request) {
  if (absl::Status s =
          Allowed(*context, "/hybridmap.v1.Query/GetOccupancyGridStream", request->map_id());
      !s.ok()) {
    return Refused<v1::OccupancyGrid>(s);
  }
  return new LaneWriteReactor<v1::OccupancyGrid>(
      lane_.get(), std::make_unique<GridSource>(this, context, *request));
}

}  // namespace hybridmap::service
