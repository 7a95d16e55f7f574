#include "sim/raycaster.h"

#include <embree3/rtcore.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstring>
#include <thread>

#include "absl/strings/str_cat.h"

namespace hybridmap::sim {
namespace {

// Rays per work item of the parallel loop: large enough to amortise the atomic, small enough
// to balance two cores.
constexpr size_t kRaysPerBlock = 2048;
// Rays in one Embree stream call (rtcIntersect1M) within a block.
constexpr size_t kRaysPerStream = 256;

RTCGeometry NewTriangleGeometry(RTCDevice device, const TriangleMesh& mesh) {
  RTCGeometry geom = rtcNewGeometry(device, RTC_GEOMETRY_TYPE_TRIANGLE);
  auto* v = static_cast<float*>(rtcSetNewGeometryBuffer(
      geom, RTC_BUFFER_TYPE_VERTEX, 0, RTC_FORMAT_FLOAT3, 3 * sizeof(float), mesh.vertices.size()));
  for (size_t i = 0; i < mesh.vertices.size(); ++i) {
    std::memcpy(v + 3 * i, mesh.vertices[i].data(), 3 * sizeof(float));
  }
  auto* idx = static_cast<unsigned*>(rtcSetNewGeometryBuffer(geom, RTC_BUFFER_TYPE_INDEX, 0,
                                                             RTC_FORMAT_UINT3, 3 * sizeof(unsigned),
                                                             mesh.triangles.size()));
  for (size_t i = 0; i < mesh.triangles.size(); ++i) {
    for (int k = 0; k < 3; ++k) idx[3 * i + k] = static_cast<unsigned>(mesh.triangles[i][k]);
  }
  rtcCommitGeometry(geom);
  return geom;
}

}  // namespace

struct Raycaster::Impl {
  RTCDevice device = nullptr;
  RTCScene static_scene = nullptr;
  RTCScene top_scene = nullptr;      // instance of static_scene + dynamic geometries
  std::vector<RTCGeometry> dynamic;  // nullptr until first UpdateDynamic
  std::vector<size_t> dynamic_vertices;
  std::vector<unsigned> dynamic_geom_id;  // geomID in top_scene, per dynamic index
  std::vector<int> dynamic_of_geom_id;    // inverse, indexed by top-level geomID

  ~Impl() {
    for (RTCGeometry g : dynamic) {
      if (g != nullptr) rtcReleaseGeometry(g);
    }
    if (top_scene != nullptr) rtcReleaseScene(top_scene);
    if (static_scene != nullptr) rtcReleaseScene(static_scene);
    if (device != nullptr) rtcReleaseDevice(device);
  }
};

Raycaster::Raycaster(std::unique_ptr<Impl> impl, int num_static, int num_threads)
    : impl_(std::move(impl)), num_static_(num_static), num_threads_(num_threads) {}

Raycaster::~Raycaster() = default;

absl::StatusOr<std::unique_ptr<Raycaster>> Raycaster::Create(
    const std::vector<const TriangleMesh*>& static_meshes, int num_dynamic, int num_threads) {
  auto impl = std::make_unique<Impl>();
  impl->device = rtcNewDevice(nullptr);
  if (impl->device == nullptr) {
    return absl::InternalError(absl::StrCat("Embree: cannot create a device (error ",
                                            static_cast<int>(rtcGetDeviceError(nullptr)), ")"));
  }
  impl->static_scene = rtcNewScene(impl->device);
  rtcSetSceneBuildQuality(impl->static_scene, RTC_BUILD_QUALITY_HIGH);
  for (size_t i = 0; i < static_meshes.size(); ++i) {
    // Empty meshes still take a geomID so surface indices stay aligned.
    TriangleMesh placeholder;
    const TriangleMesh& mesh = static_meshes[i]->empty() ? placeholder : *static_meshes[i];
    RTCGeometry geom = NewTriangleGeometry(impl->device, mesh);
    rtcAttachGeometryByID(impl->static_scene, geom, static_cast<unsigned>(i));
    rtcReleaseGeometry(geom);
  }
  rtcCommitScene(impl->static_scene);
  impl->top_scene = rtcNewScene(impl->device);
  rtcSetSceneFlags(impl->top_scene, RTC_SCENE_FLAG_DYNAMIC);
  rtcSetSceneBuildQuality(impl->top_scene, RTC_BUILD_QUALITY_LOW);
  RTCGeometry instance = rtcNewGeometry(impl->device, RTC_GEOMETRY_TYPE_INSTANCE);
  rtcSetGeometryInstancedScene(instance, impl->static_scene);
  const float identity[12] = {1, 0, 0, 0, 1, 0, 0, 0, 1, 0, 0, 0};
  rtcSetGeometryTransform(instance, 0, RTC_FORMAT_FLOAT3X4_COLUMN_MAJOR, identity);
  rtcCommitGeometry(instance);
  rtcAttachGeometryByID(impl->top_scene, instance, 0);
  rtcReleaseGeometry(instance);
  rtcCommitScene(impl->top_scene);
  impl->dynamic.assign(static_cast<size_t>(std::max(num_dynamic, 0)), nullptr);
  impl->dynamic_vertices.assign(impl->dynamic.size(), 0);
  impl->dynamic_geom_id.assign(impl->dynamic.size(), RTC_INVALID_GEOMETRY_ID);
  impl->dynamic_of_geom_id.assign(impl->dynamic.size() + 1, -1);
  if (const RTCError e = rtcGetDeviceError(impl->device); e != RTC_ERROR_NONE) {
    return absl::InternalError(
        absl::StrCat("Embree error ", static_cast<int>(e), " building the scene"));
  }
  if (num_threads <= 0)
    num_threads = static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
  return std::unique_ptr<Raycaster>(
      new Raycaster(std::move(impl), static_cast<int>(static_meshes.size()), num_threads));
}

absl::Status Raycaster::UpdateDynamic(int index, const TriangleMesh& mesh) {
  if (index < 0 || index >= static_cast<int>(impl_->dynamic.size())) {
    return absl::OutOfRangeError(absl::StrCat("no dynamic surface ", index));
  }
  RTCGeometry& geom = impl_->dynamic[static_cast<size_t>(index)];
  if (geom == nullptr) {
    geom = NewTriangleGeometry(impl_->device, mesh);
    const unsigned id = static_cast<unsigned>(index) + 1;  // 0 is the static instance
    rtcAttachGeometryByID(impl_->top_scene, geom, id);
    impl_->dynamic_vertices[static_cast<size_t>(index)] = mesh.vertices.size();
    impl_->dynamic_geom_id[static_cast<size_t>(index)] = id;
    impl_->dynamic_of_geom_id[id] = index;
  } else {
    if (mesh.vertices.size() != impl_->dynamic_vertices[static_cast<size_t>(index)]) {
      return absl::InvalidArgumentError("dynamic surface changed its vertex count");
    }
    auto* v = static_cast<float*>(rtcGetGeometryBufferData(geom, RTC_BUFFER_TYPE_VERTEX, 0));
    for (size_t i = 0; i < mesh.vertices.size(); ++i) {
      std::memcpy(v + 3 * i, mesh.vertices[i].data(), 3 * sizeof(float));
    }
    rtcUpdateGeometryBuffer(geom, RTC_BUFFER_TYPE_VERTEX, 0);
    rtcCommitGeometry(geom);
  }
  rtcCommitScene(impl_->top_scene);
  if (const RTCError e = rtcGetDeviceError(impl_->device); e != RTC_ERROR_NONE) {
    return absl::InternalError(absl::StrCat("Embree error ", static_cast<int>(e), " updating"));
  }
  return absl::OkStatus();
}

void Raycaster::Cast(const Eigen::Isometry3f& map_from_sensor,
                     const std::vector<Eigen::Vector3f>& directions, float max_range_m,
                     std::vector<RayHit>* hits) const {
  hits->assign(directions.size(), RayHit{});
  const Eigen::Matrix3f rotation = map_from_sensor.linear();
  const Eigen::Vector3f origin = map_from_sensor.translation();
  std::atomic<size_t> next_block{0};
  const size_t num_blocks = (directions.size() + kRaysPerBlock - 1) / kRaysPerBlock;
  auto worker = [&] {
    RTCIntersectContext context;
    rtcInitIntersectContext(&context);
    context.flags = RTC_INTERSECT_CONTEXT_FLAG_COHERENT;
    std::vector<RTCRayHit> rays(kRaysPerStream);
    for (size_t block = next_block++; block < num_blocks; block = next_block++) {
      const size_t block_end = std::min(directions.size(), (block + 1) * kRaysPerBlock);
      for (size_t begin = block * kRaysPerBlock; begin < block_end; begin += kRaysPerStream) {
        const size_t n = std::min(kRaysPerStream, block_end - begin);
        for (size_t i = 0; i < n; ++i) {
          const Eigen::Vector3f d = rotation * directions[begin + i];
          RTCRayHit& r = rays[i];
          r.ray.org_x = origin.x();
          r.ray.org_y = origin.y();
          r.ray.org_z = origin.z();
          r.ray.dir_x = d.x();
          r.ray.dir_y = d.y();
          r.ray.dir_z = d.z();
          r.ray.tnear = 0.0f;
          r.ray.tfar = max_range_m;
          r.ray.time = 0.0f;
          r.ray.mask = 0xFFFFFFFFu;
          r.ray.id = static_cast<unsigned>(i);
          r.ray.flags = 0;
          r.hit.geomID = RTC_INVALID_GEOMETRY_ID;
          r.hit.instID[0] = RTC_INVALID_GEOMETRY_ID;
        }
        rtcIntersect1M(impl_->top_scene, &context, rays.data(), static_cast<unsigned>(n),
                       sizeof(RTCRayHit));
        for (size_t i = 0; i < n; ++i) {
          const RTCRayHit& r = rays[i];
          if (r.hit.geomID == RTC_INVALID_GEOMETRY_ID) continue;
          RayHit& h = (*hits)[begin + i];
          h.range_m = r.ray.tfar;
          h.surface = r.hit.instID[0] != RTC_INVALID_GEOMETRY_ID
                          ? static_cast<int32_t>(r.hit.geomID)
                          : num_static_ + impl_->dynamic_of_geom_id[r.hit.geomID];
          const Eigen::Vector3f ng(r.hit.Ng_x, r.hit.Ng_y, r.hit.Ng_z);
          const Eigen::Vector3f d(r.ray.dir_x, r.ray.dir_y, r.ray.dir_z);
          const float norm = ng.norm();
          h.cos_incidence = norm > 0.0f ? std::abs(ng.dot(d)) / norm : 0.0f;
        }
      }
    }
  };
  std::vector<std::thread> threads;
  const int extra = std::min<int>(num_threads_, static_cast<int>(num_blocks)) - 1;
  for (int t = 0; t < extra; ++t) threads.emplace_back(worker);
  worker();
  for (std::thread& t : threads) t.join();
}

}  // namespace hybridmap::sim
