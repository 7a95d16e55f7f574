// Ray casting against the scene with Embree 3: static surfaces in one BVH (built once), dynamic
// ones (people) in a small top-level scene rebuilt when they move.
//
// Thread safety: Cast() is const and may run concurrently with other Cast() calls; it spreads
// its rays over `num_threads` worker threads itself. UpdateDynamic() must not overlap any Cast().
#ifndef HYBRIDMAP_SIM_RAYCASTER_H_
#define HYBRIDMAP_SIM_RAYCASTER_H_

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <cstdint>
#include <limits>
#include <memory>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "sim/mesh.h"

namespace hybridmap::sim {

struct RayHit {
  float range_m = std::numeric_limits<float>::infinity();  // along the unit direction; inf: none
  float cos_incidence = 0.0f;  // |cos| of the angle between ray and surface normal
  int32_t surface = -1;        // index: static surfaces first, then dynamic ones; -1: no hit
  bool hit() const { return surface >= 0; }
};

class Raycaster {
 public:
  // `static_meshes` (map frame) are copied into Embree; `num_dynamic` dynamic surfaces get their
  // geometry from UpdateDynamic(), each with a fixed vertex/triangle count set by its first call.
  // `num_threads` <= 0: one per hardware thread.
  static absl::StatusOr<std::unique_ptr<Raycaster>> Create(
      const std::vector<const TriangleMesh*>& static_meshes, int num_dynamic, int num_threads = 0);
  ~Raycaster();
  Raycaster(const Raycaster&) = delete;
  Raycaster& operator=(const Raycaster&) = delete;

  int num_static() const { return num_static_; }
  int num_threads() const { return num_threads_; }

  // Replaces dynamic surface `index` (map frame) and rebuilds the top-level scene.
  absl::Status UpdateDynamic(int index, const TriangleMesh& mesh);

  // Casts one ray per direction (sensor frame, unit length) from the sensor origin
  // `map_from_sensor`, up to `max_range_m`. `hits` is resized to directions.size(); hit i
  // belongs to direction i whatever the thread schedule, so results are deterministic.
  void Cast(const Eigen::Isometry3f& map_from_sensor,
            const std::vector<Eigen::Vector3f>& directions, float max_range_m,
            std::vector<RayHit>* hits) const;

 private:
  struct Impl;
  explicit Raycaster(std::unique_ptr<Impl> impl, int num_static, int num_threads);
  std::unique_ptr<Impl> impl_;
  int num_static_ = 0;
  int num_threads_ = 1;
};

}  // namespace hybridmap::sim

#endif  // HYBRIDMAP_SIM_RAYCASTER_H_
