#include "web/json.h"

#include <Eigen/Geometry>
#include <cmath>

#include "absl/strings/str_format.h"
#include "core/plane_kind_name.h"

namespace hybridmap::web {
namespace {

using nlohmann::json;

json Vec(const Eigen::Vector3d& v) { return {v.x(), v.y(), v.z()}; }

// Mesh vertices and plane outlines to the millimetre (the map's voxels are 2 cm): the JSON of the
// demo map's meshes is 2.5× smaller than with every float digit.
double Millimetres(float v) { return std::round(static_cast<double>(v) * 1000.0) / 1000.0; }
json MillimetreVec(const Eigen::Vector3f& v) {
  return {Millimetres(v.x()), Millimetres(v.y()), Millimetres(v.z())};
}

}  // namespace

json PoseJson(const core::Pose& pose) {
  const Eigen::Quaterniond& q = pose.rotation;
  const Eigen::Vector3d x = q * Eigen::Vector3d::UnitX();
  return {{"x", pose.translation.x()},
          {"y", pose.translation.y()},
          {"z", pose.translation.z()},
          {"qx", q.x()},
          {"qy", q.y()},
          {"qz", q.z()},
          {"qw", q.w()},
          {"yaw", std::atan2(x.y(), x.x())}};
}

json KeyJson(const core::TileKey& key) {
  return {{"layer", core::LayerName(key.layer)},
          {"lod", key.lod},
          {"ix", key.ix},
          {"iy", key.iy},
          {"iz", key.iz}};
}

json MapsJson(const std::vector<client::MapSummary>& maps) {
  json out = json::array();
  for (const client::MapSummary& m : maps) {
    out.push_back(
        {{"map_id", m.map_id}, {"description", m.description}, {"created_ns", m.created_ns}});
  }
  return out;
}

json MapInfoJson(const client::MapInfo& info) {
  json versions = json::array();
  for (const client::VersionInfo& v : info.versions) {
    versions.push_back({{"version", v.version},
                        {"cause", v.cause},
                        {"created_ns", v.created_ns},
                        {"tiles_put", v.tiles_put},
                        {"tiles_removed", v.tiles_removed}});
  }
  const bool empty = info.bounds_empty();
  return {{"map_id", info.summary.map_id},
          {"description", info.summary.description},
          {"version", info.version},
          {"oldest_version", info.oldest_version},
          {"versions", versions},
          {"scans", info.scans},
          {"registered", info.registered},
          {"points", info.points},
          {"robot_ids", info.robot_ids},
          {"tile_edge_m", info.tile_edge_m},
          {"voxel_leaf_m", info.voxel_leaf_m},
          {"bounds", empty ? json(nullptr)
                           : json{{"min", Vec(info.bounds_min)}, {"max", Vec(info.bounds_max)}}},
          {"hybrid_version", info.hybrid_version},
          {"hybrid_current", info.hybrid_current()},
          {"models", info.models}};
}

json TileListJson(const client::TileList& list) {
  json tiles = json::array();
  for (const client::TileInfo& t : list.tiles) {
    tiles.push_back({{"key", KeyJson(t.key)},
                     {"parts", t.parts},
                     {"bytes", t.bytes},
                     {"point_count", t.point_count},
                     {"content_hash", absl::StrFormat("%016x", t.content_hash)},
                     {"written_in_version", t.written_in_version}});
  }
  return {{"map_id", list.map_id},
          {"version", list.version},
          {"tile_edge_m", list.tile_edge_m},
          {"voxel_leaf_m", list.voxel_leaf_m},
          {"tiles", tiles}};
}

json StructureJson(const std::vector<core::StructurePlane>& planes) {
  json out = json::array();
  for (const core::StructurePlane& p : planes) {
    json outline = json::array();
    for (const Eigen::Vector3f& v : p.outline) outline.push_back(MillimetreVec(v));
    out.push_back(
        {{"id", p.id},
         {"kind", core::PlaneKindName(p.kind)},
         {"coefficients",
          {p.coefficients.x(), p.coefficients.y(), p.coefficients.z(), p.coefficients.w()}},
         {"outline", outline},
         {"inliers", p.inliers.size()}});
  }
  return out;
}

json ObjectsJson(const std::vector<core::ObjectInstance>& objects) {
  json out = json::array();
  for (const core::ObjectInstance& o : objects) {
    out.push_back({{"id", o.id},
                   {"model_id", o.model_id},
                   {"class", o.class_name},
                   {"pose", PoseJson(o.pose)},
                   {"size", Vec(o.size)},
                   {"bbox_min", Vec(o.bbox_min)},
                   {"bbox_max", Vec(o.bbox_max)},
                   {"confidence", o.confidence},
                   {"fitness_rmse_m", o.fitness_rmse_m}});
  }
  return out;
}

json MeshesJson(const std::vector<core::TriangleMesh>& meshes) {
  json out = json::array();
  for (const core::TriangleMesh& m : meshes) {
    std::vector<double> vertices;
    vertices.reserve(m.vertices.size() * 3);
    for (const Eigen::Vector3f& v : m.vertices) {
      vertices.insert(vertices.end(), {Millimetres(v.x()), Millimetres(v.y()), Millimetres(v.z())});
    }
    std::vector<int> triangles;
    triangles.reserve(m.triangles.size() * 3);
    for (const Eigen::Vector3i& t : m.triangles) {
      triangles.insert(triangles.end(), {t[0], t[1], t[2]});
    }
    out.push_back({{"id", m.id}, {"vertices", vertices}, {"triangles", triangles}});
  }
  return out;
}

json TrajectoryJson(const client::Trajectory& trajectory) {
  json poses = json::array();
  for (const client::TrajectoryPose& p : trajectory.poses) {
    poses.push_back({{"session_id", p.session_id},
                     {"robot_id", p.robot_id},
                     {"seq", p.seq},
                     {"stamp_ns", p.stamp_ns},
                     {"state", client::ScanStateName(p.state)},
                     {"pose", PoseJson(p.pose)},
                     {"version", p.version}});
  }
  return {{"map_id", trajectory.map_id}, {"version", trajectory.version}, {"poses", poses}};
}

json GridJson(const client::OccupancyGrid& grid) {
  return {
      {"map_id", grid.map_id},     {"version", grid.version}, {"resolution_m", grid.resolution_m},
      {"width", grid.width},       {"height", grid.height},   {"origin", Vec(grid.origin)},
      {"occupied", grid.occupied}, {"free", grid.free},       {"cells", grid.cells}};
}

json DiffJson(const client::MapDiff& diff) {
  json tiles = json::array();
  for (const client::TileChange& c : diff.tiles) {
    tiles.push_back({{"kind", client::ChangeKindName(c.kind)},
                     {"key", KeyJson(c.key)},
                     {"to_bytes", c.to_bytes},
                     {"written_in_version", c.written_in_version}});
  }
  json objects = json::array();
  for (const client::ObjectChange& c : diff.objects) {
    json change{{"kind", client::ChangeKindName(c.kind)}, {"object_id", c.object_id}};
    for (const auto& [name, record] : {std::pair{"from", &c.from}, {"to", &c.to}}) {
      if (!record->has_value()) continue;
      change[name] = {{"class", (*record)->class_name},
                      {"model_id", (*record)->model_id},
                      {"pose", PoseJson((*record)->pose)},
                      {"score", (*record)->score}};
    }
    objects.push_back(std::move(change));
  }
  return {{"map_id", diff.map_id},
          {"from_version", diff.from_version},
          {"to_version", diff.to_version},
          {"tiles", tiles},
          {"objects", objects}};
}

json EventJson(const client::MapEvent& event) {
  json changed = json::array();
  for (const core::TileKey& key : event.changed) changed.push_back(KeyJson(key));
  return {{"map_id", event.map_id},
          {"version", event.version},
          {"cause", event.cause},
          {"created_ns", event.created_ns},
          {"changed", changed}};
}

json ModelsJson(const std::vector<client::ModelInfo>& models) {
  json out = json::array();
  for (const client::ModelInfo& m : models) {
    out.push_back({{"model_id", m.model_id},
                   {"class", m.class_name},
                   {"size", {m.size_m.x(), m.size_m.y(), m.size_m.z()}},
                   {"vertices", m.vertices},
                   {"triangles", m.triangles},
                   {"uploaded", m.uploaded},
                   {"mesh_bytes", m.mesh_bytes}});
  }
  return out;
}

json ObjectHistoryJson(const client::ObjectHistory& history) {
  json objects = json::array();
  for (const auto& [id, v] : history.objects) {
    objects.push_back(
        {{"id", id}, {"first_version", v.first_version}, {"changed_in", v.changed_in}});
  }
  return {{"version", history.version},
          {"since_version", history.since_version},
          {"objects", std::move(objects)}};
}

}  // namespace hybridmap::web
