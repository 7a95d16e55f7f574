// The web gateway's JSON (docs/web.md): the client library's answers as nlohmann::json, in the
// shapes the HTTP API documents. Pure conversions, no I/O.
#ifndef HYBRIDMAP_WEB_JSON_H_
#define HYBRIDMAP_WEB_JSON_H_

#include <nlohmann/json.hpp>
#include <vector>

#include "client/client.h"
#include "client/object_history.h"
#include "core/hybrid_map.h"
#include "core/pose.h"
#include "core/tile_key.h"

namespace hybridmap::web {

nlohmann::json PoseJson(const core::Pose& pose);  // {x, y, z, qx, qy, qz, qw, yaw}
nlohmann::json KeyJson(const core::TileKey& key);
nlohmann::json MapsJson(const std::vector<client::MapSummary>& maps);
nlohmann::json MapInfoJson(const client::MapInfo& info);
nlohmann::json TileListJson(const client::TileList& list);
// Planes (kind, coefficients, outline, inlier count), objects (pose, size, box, confidence),
// meshes (flat vertex and index arrays).
nlohmann::json StructureJson(const std::vector<core::StructurePlane>& planes);
nlohmann::json ObjectsJson(const std::vector<core::ObjectInstance>& objects);
nlohmann::json MeshesJson(const std::vector<core::TriangleMesh>& meshes);
nlohmann::json TrajectoryJson(const client::Trajectory& trajectory);
nlohmann::json GridJson(const client::OccupancyGrid& grid);
nlohmann::json DiffJson(const client::MapDiff& diff);
nlohmann::json EventJson(const client::MapEvent& event);
// [{model_id, class, size, vertices, triangles, uploaded, mesh_bytes}]
nlohmann::json ModelsJson(const std::vector<client::ModelInfo>& models);
// {version, since_version, objects: [{id, first_version, changed_in}]}, objects by id.
nlohmann::json ObjectHistoryJson(const client::ObjectHistory& history);

}  // namespace hybridmap::web

#endif  // HYBRIDMAP_WEB_JSON_H_
