#include "mapping/geometry/free_space.h"

#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <vector>

namespace hybridmap::mapping {
namespace {

struct Box {
  Eigen::Vector3d min, max;
};

// Distance along the unit ray to the nearest box, infinity when none (slab test).
double Cast(const std::vector<Box>& scene, const Eigen::Vector3d& o, const Eigen::Vector3d& d) {
  double best = std::numeric_limits<double>::infinity();
  for (const Box& b : scene) {
    double t0 = 0.0, t1 = best;
    for (int a = 0; a < 3 && t0 <= t1; ++a) {
      if (std::abs(d[a]) < 1e-12) {
        if (o[a] < b.min[a] || o[a] > b.max[a]) t0 = t1 + 1;
        continue;
      }
      double near = (b.min[a] - o[a]) / d[a], far = (b.max[a] - o[a]) / d[a];
      if (near > far) std::swap(near, far);
      t0 = std::max(t0, near);
      t1 = std::min(t1, far);
    }
    if (t0 <= t1 && t0 > 0.0) best = t0;
  }
  return best;
}

// A camera at `origin` looking along +x (yaw `yaw_rad`), ±60° × −40..+30° at 0.5°, 10 m.
core::PointCloud Scan(const std::vector<Box>& scene, const Eigen::Vector3d& origin,
                      double yaw_rad = 0.0) {
  core::PointCloud cloud;
  constexpr double kDeg = M_PI / 180.0;
  for (double az = -60; az <= 60; az += 0.5) {
    for (double el = -40; el <= 30; el += 0.5) {
      const double a = yaw_rad + az * kDeg, e = el * kDeg;
      const Eigen::Vector3d d(std::cos(e) * std::cos(a), std::cos(e) * std::sin(a), std::sin(e));
      const double t = Cast(scene, origin, d);
      if (t < 10.0) cloud.points.push_back((origin + t * d).cast<float>());
    }
  }
  return cloud;
}

// A room: floor z = 0, far wall at x = 6, side walls at y = ±1.5 (a corridor), 3 m high.
std::vector<Box> Room() {
  return {{{-1, -2, -0.1}, {7, 2, 0}},
          {{6, -2, 0}, {6.2, 2, 3}},
          {{-1, 1.5, 0}, {7, 1.7, 3}},
          {{-1, -1.7, 0}, {7, -1.5, 3}}};
}

size_t CountFree(const FreeSpaceMap& map, const core::PointCloud& cloud) {
  size_t removed = 0;
  map.RemoveFree(cloud, &removed);
  return removed;
}

std::unique_ptr<FreeSpaceMap> Make(const FreeSpaceOptions& options = {}) {
  auto map = FreeSpaceMap::Create(options);
  EXPECT_TRUE(map.ok()) << map.status();
  return std::move(*map);
}

TEST(FreeSpaceTest, ABoxThatMovesAwayIsClearedAndTheRoomStays) {
  std::vector<Box> with_box = Room();
  const Box box{{3.0, -0.3, 0.0}, {3.5, 0.3, 1.2}};  // a person-sized box, then gone
  with_box.push_back(box);
  auto map = Make();
  const core::PointCloud first = Scan(with_box, {0, 0, 1});
  map->AddScan(first, {0, 0, 1});
  core::PointCloud box_points, room_points;
  for (const Eigen::Vector3f& p : first.points) {
    const bool in_box = (p.cast<double>().array() >= box.min.array() - 1e-6).all() &&
                        (p.cast<double>().array() <= box.max.array() + 1e-6).all() && p.z() > 0;
    (in_box ? box_points : room_points).points.push_back(p);
  }
  ASSERT_GT(box_points.size(), 1000u);
  EXPECT_EQ(CountFree(*map, box_points), 0u);  // one scan: nothing seen through yet
  core::PointCloud all_room;
  for (int i = 1; i <= 3; ++i) {
    const Eigen::Vector3d origin(0.2 * i, 0.1 * i, 1);
    const core::PointCloud scan = Scan(Room(), origin);
    map->AddScan(scan, origin);
    all_room.points.insert(all_room.points.end(), scan.points.begin(), scan.points.end());
  }
  // All but its foot: the later scans see the floor next to it (and their rays that pass there
  // end on the floor right behind it, within the margin).
  core::PointCloud above_foot;
  for (const Eigen::Vector3f& p : box_points.points) {
    if (p.z() > 0.3f) above_foot.points.push_back(p);
  }
  EXPECT_GE(CountFree(*map, box_points), box_points.size() * 8 / 10);
  EXPECT_EQ(CountFree(*map, above_foot), above_foot.size());
  EXPECT_EQ(CountFree(*map, room_points), 0u);
  EXPECT_EQ(CountFree(*map, all_room), 0u);
  EXPECT_FALSE(map->TakeChangedFree().empty());
  EXPECT_TRUE(map->TakeChangedFree().empty());  // taken
}

TEST(FreeSpaceTest, AStaticWallSeenRepeatedlyFromOneSideStays) {
  std::vector<Box> scene = Room();
  scene.push_back({{3.03, -0.47, 0.0}, {3.43, 0.47, 0.8}});  // a cabinet, seen from the front only
  auto map = Make();
  core::PointCloud all;
  for (int i = 0; i < 20; ++i) {
    const Eigen::Vector3d origin(0.1 * i, 0.6 * std::sin(i), 1.0 + 0.02 * i);
    const core::PointCloud scan = Scan(scene, origin, 0.2 * std::sin(0.7 * i));
    map->AddScan(scan, origin);
    all.points.insert(all.points.end(), scan.points.begin(), scan.points.end());
  }
  // At most a strip along the back edge of its top, which the lower views skim 1-2 cm above
  // without seeing the top there, and of its sides seen edge-on: ≤ 0.05 % of the points.
  EXPECT_LE(CountFree(*map, all), all.size() / 2000);
  // (Known: the removed ones are on the cabinet's top back edge and its sides seen edge-on.)
}

TEST(FreeSpaceTest, AWallAndTheFloorSeenAtGrazingAnglesStay) {
  // Driving along the corridor looking along it: the side walls and the floor are seen at
  // grazing angles out to 10 m, by rays that pass within centimetres of them before their ends.
  auto map = Make();
  core::PointCloud all;
  for (int i = 0; i < 30; ++i) {
    const Eigen::Vector3d origin(-0.9 + 0.1 * i, 1.2 - 0.05 * i, 0.5 + 0.03 * i);
    const core::PointCloud scan = Scan(Room(), origin, 0.1 * std::cos(i));
    map->AddScan(scan, origin);
    all.points.insert(all.points.end(), scan.points.begin(), scan.points.end());
  }
  EXPECT_EQ(CountFree(*map, all), 0u);
}

TEST(FreeSpaceTest, PointsArrivingInSpaceSeenThroughBeforeAreFree) {
  // A person walks into space two scans saw empty: its points are free as they arrive.
  auto map = Make();
  for (int i = 0; i < 2; ++i) map->AddScan(Scan(Room(), {0, 0, 1}), {0, 0, 1});
  map->TakeChangedFree();
  std::vector<Box> scene = Room();
  scene.push_back({{2.0, -0.25, 0.0}, {2.5, 0.25, 1.7}});
  const core::PointCloud scan = Scan(scene, {0.1, 0, 1});
  map->AddScan(scan, {0.1, 0, 1});
  size_t on_person = 0;
  for (const Eigen::Vector3f& p : scan.points)
    on_person += p.x() < 2.55f && std::abs(p.y()) < 0.3f && p.z() > 0.05f;
  EXPECT_GE(CountFree(*map, scan), on_person * 9 / 10);
  EXPECT_FALSE(map->TakeChangedFree().empty());
}

TEST(FreeSpaceTest, OptionsAreValidated) {
  const auto bad = [](auto change) {
    FreeSpaceOptions o;
    change(o);
    return !FreeSpaceMap::Create(o).ok();
  };
  EXPECT_TRUE(FreeSpaceMap::Create(FreeSpaceOptions{}).ok());
  EXPECT_TRUE(bad([](FreeSpaceOptions& o) { o.voxel_m = 0; }));
  EXPECT_TRUE(bad([](FreeSpaceOptions& o) { o.voxel_m = 20; }));
  EXPECT_TRUE(bad([](FreeSpaceOptions& o) { o.pass_radius_m = 0.2; }));
  EXPECT_TRUE(bad([](FreeSpaceOptions& o) { o.end_margin_m = -1; }));
  EXPECT_TRUE(bad([](FreeSpaceOptions& o) { o.end_margin_per_m = 1; }));
  EXPECT_TRUE(bad([](FreeSpaceOptions& o) { o.min_pass_scans = 0; }));
  EXPECT_TRUE(bad([](FreeSpaceOptions& o) { o.pass_hit_ratio = -1; }));
  EXPECT_TRUE(bad([](FreeSpaceOptions& o) { o.max_rays_per_scan = 0; }));
  EXPECT_TRUE(bad([](FreeSpaceOptions& o) { o.max_ray_m = std::nan(""); }));
}

}  // namespace
}  // namespace hybridmap::mapping
