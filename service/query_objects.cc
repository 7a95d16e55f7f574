// Query.ListObjects, GetDiff's object changes and Query.GetModel: the objects layer (written by the
// hybrid pass, tile codec core/hybrid_codec.h) and the map's model library (built-in + uploaded).
#include <algorithm>
#include <map>
#include <optional>
#include <set>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/strings/str_cat.h"
#include "core/file_io.h"
#include "core/hybrid_codec.h"
#include "core/hybrid_map.h"
#include "google/protobuf/util/message_differencer.h"
#include "proto/wire.h"
#include "service/conversion.h"
#include "service/query_args.h"
#include "service/query_service.h"
#include "service/scan_intake.h"
#include "service/status.h"

namespace hybridmap::service {
namespace {

inline constexpr size_t kMaxListedObjects = 100'000;

bool Inside(const Eigen::Vector3d& p, const v1::BoundingBox& box) {
  return p.x() >= box.min().x() && p.x() <= box.max().x() && p.y() >= box.min().y() &&
         p.y() <= box.max().y() && p.z() >= box.min().z() && p.z() <= box.max().z();
}

}  // namespace

absl::StatusOr<std::vector<core::ObjectInstance>> QueryService::ReadObjects(
    grpc::ServerContextBase* context, const MapAt& at,
    const std::vector<storage::TileInfo>& tiles) {
  core::HybridMap objects;
  const core::HybridDecodeLimits limits;
  absl::Status read = VisitParts(
      context, at, tiles,
      [&](const storage::TileInfo& info, const storage::TilePart& part) -> absl::Status {
        if (absl::Status s = core::DecodeHybridPayload(part.payload, limits, &objects); !s.ok()) {
          return absl::DataLossError(absl::StrCat("objects tile ", info.key.ToString(),
                                                  " does not decode: ", s.message()));
        }
        if (objects.objects.size() > kMaxListedObjects) {
          return absl::ResourceExhaustedError(
              absl::StrCat("more than ", kMaxListedObjects, " objects; narrow the bbox"));
        }
        return absl::OkStatus();
      });
  if (!read.ok()) return read;
  return std::move(objects.objects);
}

grpc::Status QueryService::DiffObjects(grpc::ServerContextBase* context, const MapAt& from,
                                       const MapAt& to, const v1::BoundingBox* bbox, size_t limit,
                                       v1::MapDiff* response) {
  absl::StatusOr<std::vector<storage::TileInfo>> from_tiles =
      ListLayers(from, {core::Layer::kObjects}, 0, nullptr);
  if (!from_tiles.ok()) return ToGrpcStatus(from_tiles.status());
  absl::StatusOr<std::vector<storage::TileInfo>> to_tiles =
      ListLayers(to, {core::Layer::kObjects}, 0, nullptr);
  if (!to_tiles.ok()) return ToGrpcStatus(to_tiles.status());
  // An object lives in exactly one tile: only the objects of tiles that differ can differ.
  const auto content = [](const storage::TileInfo& t) {
    return std::make_pair(t.key, t.content_hash);
  };
  std::set<std::pair<core::TileKey, uint64_t>> from_content, to_content;
  for (const storage::TileInfo& t : *from_tiles) from_content.insert(content(t));
  for (const storage::TileInfo& t : *to_tiles) to_content.insert(content(t));
  std::vector<storage::TileInfo> before, after;
  for (const storage::TileInfo& t : *from_tiles) {
    if (to_content.count(content(t)) == 0) before.push_back(t);
  }
  for (const storage::TileInfo& t : *to_tiles) {
    if (from_content.count(content(t)) == 0) after.push_back(t);
  }
  absl::StatusOr<std::vector<core::ObjectInstance>> old_objects =
      ReadObjects(context, from, before);
  if (!old_objects.ok()) return ToGrpcStatus(old_objects.status());
  absl::StatusOr<std::vector<core::ObjectInstance>> new_objects = ReadObjects(context, to, after);
  if (!new_objects.ok()) return ToGrpcStatus(new_objects.status());
  // By id: [0] at from_version, [1] at to_version.
  std::map<std::string, std::pair<std::optional<v1::MapObject>, std::optional<v1::MapObject>>> ids;
  for (const core::ObjectInstance& o : *old_objects) {
    ObjectToProto(o, &ids[o.id].first.emplace());
  }
  for (const core::ObjectInstance& o : *new_objects) {
    ObjectToProto(o, &ids[o.id].second.emplace());
  }
  const auto inside = [&](const std::optional<v1::MapObject>& o) {
    if (!o.has_value()) return false;
    const v1::Vector3& p = o->pose().translation();
    return bbox == nullptr || Inside(Eigen::Vector3d(p.x(), p.y(), p.z()), *bbox);
  };
  for (auto& [id, versions] : ids) {
    auto& [was, is] = versions;
    if (!inside(was) && !inside(is)) continue;
    if (was.has_value() && is.has_value() &&
        google::protobuf::util::MessageDifferencer::Equals(*was, *is)) {
      continue;  // its tile changed, the object did not
    }
    if (static_cast<size_t>(response->objects_size()) >= limit) {
      return ToGrpcStatus(absl::ResourceExhaustedError(absl::StrCat(
          "object changes: more than the limit of ", limit,
          " (with the tile changes); narrow the bbox, layers, lods or the version range")));
    }
    v1::ObjectChange* change = response->add_objects();
    change->set_object_id(id);
    change->set_kind(!was.has_value()  ? v1::CHANGE_KIND_ADDED
                     : !is.has_value() ? v1::CHANGE_KIND_REMOVED
                                       : v1::CHANGE_KIND_CHANGED);
    if (was.has_value()) *change->mutable_from() = std::move(*was);
    if (is.has_value()) *change->mutable_to() = std::move(*is);
  }
  return grpc::Status::OK;
}

grpc::Status QueryService::ListObjectsNow(grpc::ServerContextBase* context,
                                          const v1::ListObjectsRequest* request,
                                          v1::ListObjectsResponse* response) {
  if (request->has_bbox()) {
    if (absl::Status s = CheckBox(request->bbox()); !s.ok()) return ToGrpcStatus(s);
  }
  absl::StatusOr<MapAt> at = ResolveMap(request->map_id(), request->version());
  if (!at.ok()) return ToGrpcStatus(at.status());
  // Objects go to the tile of their position (LOD 0), so the box selects their tiles.
  absl::StatusOr<std::vector<storage::TileInfo>> tiles =
      ListLayers(*at, {core::Layer::kObjects}, 0, request->has_bbox() ? &request->bbox() : nullptr);
  if (!tiles.ok()) return ToGrpcStatus(tiles.status());
  absl::StatusOr<std::vector<core::ObjectInstance>> objects = ReadObjects(context, *at, *tiles);
  if (!objects.ok()) return ToGrpcStatus(objects.status());
  std::sort(
      objects->begin(), objects->end(),
      [](const core::ObjectInstance& a, const core::ObjectInstance& b) { return a.id < b.id; });
  for (const core::ObjectInstance& o : *objects) {
    if (!request->class_name().empty() && o.class_name != request->class_name()) continue;
    if (request->has_bbox() && !Inside(o.pose.translation, request->bbox())) continue;
    ObjectToProto(o, response->add_objects());
  }
  response->set_map_id(at->map.name);
  response->set_version(at->version);
  return grpc::Status::OK;
}

grpc::Status QueryService::GetModelNow(grpc::ServerContext* /*context*/,
                                       const v1::GetModelRequest* request, v1::Model* response) {
  if (absl::Status s = engine::ValidateName(request->map_id(), "map_id"); !s.ok())
    return ToGrpcStatus(s);
  if (absl::Status s = engine::ValidateName(request->model_id(), "model_id"); !s.ok()) {
    return ToGrpcStatus(s);
  }
  for (const storage::ModelRecord& builtin : context_.builtin_models) {
    if (builtin.model_id != request->model_id()) continue;
    {
      engine::QueryReaderPool::Lease store = pool_->Acquire();
      if (absl::Status s = store->GetMap(request->map_id()).status(); !s.ok()) {
        return ToGrpcStatus(s);
      }
    }
    const std::string base = absl::StrCat(context_.models_dir, "/", builtin.model_id);
    absl::StatusOr<std::string> mesh = core::ReadFile(base + ".ply");
    if (!mesh.ok()) {
      return ToGrpcStatus(
          absl::InternalError(absl::StrCat("built-in model's mesh: ", mesh.status().message())));
    }
    absl::StatusOr<std::string> vrml = core::ReadFile(base + ".wrl");
    response->set_model_id(builtin.model_id);
    response->set_class_name(builtin.class_name);
    response->set_mesh_format("ply");
    response->set_mesh(*mesh);
    if (vrml.ok()) response->set_vrml(*vrml);
    response->set_uploaded(false);
    wire::ToProto(builtin.size_m, response->mutable_size());
    return grpc::Status::OK;
  }
  absl::StatusOr<storage::ModelRecord> model;
  {
    engine::QueryReaderPool::Lease store = pool_->Acquire();
    model = store->GetModel(request->map_id(), request->model_id());
  }
  if (!model.ok()) return ToGrpcStatus(model.status());
  response->set_model_id(model->model_id);
  response->set_class_name(model->class_name);
  response->set_mesh_format(model->mesh_format);
  response->set_mesh(model->mesh);
  response->set_uploaded(true);
  wire::ToProto(model->size_m, response->mutable_size());
  return grpc::Status::OK;
}

}  // namespace hybridmap::service
