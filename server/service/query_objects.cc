// Query.ListObjects and Query.GetModel: the objects layer (written by the hybrid pass, tile codec
// core/hybrid_codec.h) and the map's model library (built-in + uploaded).
#include <algorithm>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/strings/str_cat.h"
#include "core/hybrid_codec.h"
#include "core/hybrid_map.h"
#include "proto/wire.h"
#include "server/service/query_args.h"
#include "server/service/query_service.h"
#include "server/service/scan_intake.h"
#include "server/service/status.h"

namespace hybridmap::service {
namespace {

inline constexpr size_t kMaxListedObjects = 100'000;

bool Inside(const Eigen::Vector3d& p, const v1::BoundingBox& box) {
  return p.x() >= box.min().x() && p.x() <= box.max().x() && p.y() >= box.min().y() &&
         p.y() <= box.max().y() && p.z() >= box.min().z() && p.z() <= box.max().z();
}

void ObjectToProto(const core::ObjectInstance& o, v1::MapObject* out) {
  out->set_object_id(o.id);
  out->set_class_name(o.class_name);
  out->set_model_id(o.model_id);
  wire::ToProto(o.pose, out->mutable_pose());
  wire::ToProto(o.bbox_min, out->mutable_bbox()->mutable_min());
  wire::ToProto(o.bbox_max, out->mutable_bbox()->mutable_max());
  out->set_score(o.confidence);
  wire::ToProto(o.size, out->mutable_size());
  out->set_fitness_rmse_m(o.fitness_rmse_m);
}

// The whole file, or NOT_FOUND naming it.
absl::StatusOr<std::string> ReadFile(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return absl::NotFoundError(absl::StrCat("model file ", path, " cannot be read"));
  std::ostringstream bytes;
  bytes << in.rdbuf();
  return bytes.str();
}

}  // namespace

grpc::Status QueryService::ListObjects(grpc::ServerContext* context,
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
  core::HybridMap objects;
  const core::HybridDecodeLimits limits;
  grpc::Status read = VisitParts(
      context, *at, *tiles,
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
  std::sort(objects.objects.begin(), objects.objects.end(),
            [](const core::ObjectInstance& a, const core::ObjectInstance& b) { return a.id < b.id; });
  for (const core::ObjectInstance& o : objects.objects) {
    if (!request->class_name().empty() && o.class_name != request->class_name()) continue;
    if (request->has_bbox() && !Inside(o.pose.translation, request->bbox())) continue;
    ObjectToProto(o, response->add_objects());
  }
  response->set_map_id(at->map.name);
  response->set_version(at->version);
  return grpc::Status::OK;
}

grpc::Status QueryService::GetModel(grpc::ServerContext* /*context*/,
                                    const v1::GetModelRequest* request, v1::Model* response) {
  if (absl::Status s = ValidateName(request->map_id(), "map_id"); !s.ok()) return ToGrpcStatus(s);
  if (absl::Status s = ValidateName(request->model_id(), "model_id"); !s.ok()) {
    return ToGrpcStatus(s);
  }
  for (const storage::ModelRecord& builtin : context_.builtin_models) {
    if (builtin.model_id != request->model_id()) continue;
    {
      QueryReaderPool::Lease store = pool_->Acquire();
      if (absl::Status s = store->GetMap(request->map_id()).status(); !s.ok()) {
        return ToGrpcStatus(s);
      }
    }
    const std::string base = absl::StrCat(context_.models_dir, "/", builtin.model_id);
    absl::StatusOr<std::string> mesh = ReadFile(base + ".ply");
    if (!mesh.ok()) return ToGrpcStatus(absl::InternalError(mesh.status().message()));
    absl::StatusOr<std::string> vrml = ReadFile(base + ".wrl");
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
    QueryReaderPool::Lease store = pool_->Acquire();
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
