// Sensor models against synthetic scenes whose truth is known exactly.
#include "sim/sensors.h"

#include <gtest/gtest.h>

#include <cmath>
#include <numeric>

#include "sim/raycaster.h"

namespace hybridmap::sim {
namespace {

// A wall perpendicular to x at distance `x_m`, 40 m wide and high, centred on the sensor.
TriangleMesh WallAt(float x_m) {
  TriangleMesh m;
  m.AddBox(Eigen::Vector3f(x_m, -20, -20), Eigen::Vector3f(x_m + 0.2f, 20, 20));
  return m;
}

struct Cast {
  std::vector<RayHit> hits;
  std::vector<float> reflectivity;
};

Cast CastAgainst(const std::vector<TriangleMesh>& meshes, const SensorModel& sensor,
                 float reflectivity = 0.6f) {
  std::vector<const TriangleMesh*> ptrs;
  for (const TriangleMesh& m : meshes) ptrs.push_back(&m);
  auto raycaster = Raycaster::Create(ptrs, 0);
  EXPECT_TRUE(raycaster.ok()) << raycaster.status();
  Cast c;
  (*raycaster)
      ->Cast(Eigen::Isometry3f::Identity(), sensor.directions(), sensor.trace_range_m(), &c.hits);
  c.reflectivity.assign(meshes.size(), reflectivity);
  return c;
}

struct Stats {
  double mean = 0.0;
  double sigma = 0.0;
  size_t n = 0;
};
Stats Compute(const std::vector<double>& v) {
  Stats s;
  s.n = v.size();
  s.mean = std::accumulate(v.begin(), v.end(), 0.0) / static_cast<double>(v.size());
  double sq = 0.0;
  for (double x : v) sq += (x - s.mean) * (x - s.mean);
  s.sigma = std::sqrt(sq / static_cast<double>(v.size() - 1));
  return s;
}

Lms200Options NoMixing(Lms200Options o) {
  o.mixed_pixel_probability = 0.0;
  return o;
}

TEST(RaycasterTest, RayToAKnownWallHitsAtTheExactRange) {
  const auto sensor = MakeLms200();
  const Cast c = CastAgainst({WallAt(5.0f)}, *sensor);
  size_t checked = 0;
  for (size_t i = 0; i < c.hits.size(); ++i) {
    const Eigen::Vector3f& d = sensor->directions()[i];
    if (d.x() < 0.5f) continue;  // rays that reach the front face within 10 m
    ASSERT_TRUE(c.hits[i].hit());
    EXPECT_NEAR(c.hits[i].range_m, 5.0f / d.x(), 1e-4f);
    EXPECT_NEAR(c.hits[i].cos_incidence, d.x(), 1e-4f);
    ++checked;
  }
  EXPECT_GT(checked, 20000u);
}

TEST(RaycasterTest, DynamicSurfacesMoveAndAreReportedAfterTheStaticOnes) {
  const TriangleMesh wall = WallAt(8.0f);
  auto raycaster = Raycaster::Create({&wall}, 1, 2);
  ASSERT_TRUE(raycaster.ok()) << raycaster.status();
  const std::vector<Eigen::Vector3f> forward = {Eigen::Vector3f::UnitX()};
  std::vector<RayHit> hits;
  (*raycaster)->Cast(Eigen::Isometry3f::Identity(), forward, 50.0f, &hits);
  EXPECT_NEAR(hits[0].range_m, 8.0f, 1e-4f);  // no person placed yet
  EXPECT_EQ(hits[0].surface, 0);
  for (const float x : {3.0f, 5.0f}) {
    TriangleMesh person;
    person.AddBox(Eigen::Vector3f(x, -0.3f, -1.0f), Eigen::Vector3f(x + 0.4f, 0.3f, 1.0f));
    ASSERT_TRUE((*raycaster)->UpdateDynamic(0, person).ok());
    (*raycaster)->Cast(Eigen::Isometry3f::Identity(), forward, 50.0f, &hits);
    EXPECT_NEAR(hits[0].range_m, x, 1e-4f);
    EXPECT_EQ(hits[0].surface, 1);  // num_static + 0
  }
  TriangleMesh other;
  other.AddCylinder(Eigen::Vector3f::Zero(), 1.0f, 1.0f, 8);
  EXPECT_EQ((*raycaster)->UpdateDynamic(0, other).code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ((*raycaster)->UpdateDynamic(1, other).code(), absl::StatusCode::kOutOfRange);
}

TEST(RaycasterTest, RaysBeyondTheMaximumRangeMissAndSensorPoseIsApplied) {
  const TriangleMesh wall = WallAt(8.0f);
  auto raycaster = Raycaster::Create({&wall}, 0);
  ASSERT_TRUE(raycaster.ok());
  std::vector<RayHit> hits;
  (*raycaster)->Cast(Eigen::Isometry3f::Identity(), {Eigen::Vector3f::UnitX()}, 7.5f, &hits);
  EXPECT_FALSE(hits[0].hit());
  // Sensor at x = 2 turned by 90°: its +y axis looks along the map's -x, its -y along +x.
  Eigen::Isometry3f pose = Eigen::Isometry3f::Identity();
  pose.translate(Eigen::Vector3f(2.0f, 0.0f, 0.0f));
  pose.rotate(Eigen::AngleAxisf(static_cast<float>(M_PI_2), Eigen::Vector3f::UnitZ()));
  (*raycaster)->Cast(pose, {-Eigen::Vector3f::UnitY()}, 50.0f, &hits);
  EXPECT_NEAR(hits[0].range_m, 6.0f, 1e-4f);
}

TEST(Lms200Test, WallRangeIsRightWithinNoise) {
  const auto sensor = MakeLms200();  // cm mode: σ 1 cm, 1 cm resolution
  const Cast c = CastAgainst({WallAt(4.0f)}, *sensor);
  std::mt19937_64 rng(7);
  const core::PointCloud cloud = sensor->Measure(c.hits, c.reflectivity, &rng);
  size_t on_wall = 0;
  for (const Eigen::Vector3f& p : cloud.points) {
    if (p.x() < 3.0f) continue;
    const float true_range = 4.0f * p.norm() / p.x();  // along the same ray
    EXPECT_NEAR(p.norm(), true_range, 0.05f);          // 5 σ
    ++on_wall;
  }
  EXPECT_GT(on_wall, 20000u);
}

TEST(Lms200Test, NoiseStatisticsMatchTheConfiguredModel) {
  for (const double resolution : {0.0, 0.01}) {
    Lms200Options o = NoMixing(Lms200Options{});
    o.resolution_m = resolution;
    const auto sensor = MakeLms200(o);
    const Cast c = CastAgainst({WallAt(3.0f)}, *sensor);
    std::mt19937_64 rng(11);
    const core::PointCloud cloud = sensor->Measure(c.hits, c.reflectivity, &rng);
    std::vector<double> errors;
    for (const Eigen::Vector3f& p : cloud.points) {
      if (p.x() < 2.5f) continue;
      const Eigen::Vector3f d = p.normalized();
      errors.push_back(p.norm() - 3.0 / d.x());
    }
    const Stats s = Compute(errors);
    ASSERT_GT(s.n, 30000u);
    // σ of N(0, 1 cm) rounded to 1 cm: sqrt(σ² + q²/12) = 1.041 cm.
    const double expected_sigma = std::sqrt(0.01 * 0.01 + resolution * resolution / 12.0);
    EXPECT_NEAR(s.mean, 0.0, 0.0005) << "resolution " << resolution;
    EXPECT_NEAR(s.sigma, expected_sigma, 0.03 * expected_sigma) << "resolution " << resolution;
  }
}

TEST(Lms200Test, MmModeDropsBeyondEightMetresAndIsFiner) {
  const auto sensor = MakeLms200(NoMixing(Lms200Options::MmMode()));
  const Cast c = CastAgainst({WallAt(6.0f)}, *sensor);
  std::mt19937_64 rng(3);
  const core::PointCloud cloud = sensor->Measure(c.hits, c.reflectivity, &rng);
  std::vector<double> errors;
  for (const Eigen::Vector3f& p : cloud.points) {
    EXPECT_LE(p.norm(), 8.0f + 1e-4f);
    if (p.x() > 5.5f) errors.push_back(p.norm() - 6.0 / p.normalized().x());
  }
  const Stats s = Compute(errors);
  EXPECT_NEAR(s.sigma, 0.005, 0.0003);
  // Rays of the wall that are longer than 8 m give no return: the wall appears as a disc.
  size_t hits_within_8m = 0;
  for (const RayHit& h : c.hits) hits_within_8m += (h.hit() && h.range_m <= 8.0f) ? 1 : 0;
  EXPECT_NEAR(static_cast<double>(cloud.size()), static_cast<double>(hits_within_8m),
              0.002 * hits_within_8m);
}

TEST(Lms200Test, MixedPixelsAppearAtDepthEdgesOnly) {
  // A 1 m box 2 m ahead in front of a wall at 6 m: edge beams straddle 2 m and 6 m.
  TriangleMesh box;
  box.AddBox(Eigen::Vector3f(2.0f, -0.5f, -0.5f), Eigen::Vector3f(3.0f, 0.5f, 0.5f));
  for (const double probability : {0.0, 0.5}) {
    Lms200Options o;
    o.mixed_pixel_probability = probability;
    o.sigma_m = 0.001;
    o.resolution_m = 0.0;
    const auto sensor = MakeLms200(o);
    const Cast c = CastAgainst({WallAt(6.0f), box}, *sensor);
    std::mt19937_64 rng(5);
    std::vector<int32_t> labels;
    const core::PointCloud cloud = sensor->Measure(c.hits, c.reflectivity, &rng, &labels);
    ASSERT_EQ(labels.size(), cloud.size());
    size_t floating = 0;  // neither on the box's front face nor on the wall
    for (size_t i = 0; i < cloud.size(); ++i) {
      const Eigen::Vector3f& p = cloud.points[i];
      if (p.x() < 0.0f) continue;
      const bool on_box = std::abs(p.x() - 2.0f) < 0.01f ||
                          (std::abs(p.y()) > 0.49f && p.x() < 3.01f) ||
                          (std::abs(p.z()) > 0.49f && p.x() < 3.01f);
      const bool on_wall = std::abs(p.x() - 6.0f) < 0.01f;
      floating += (!on_box && !on_wall) ? 1 : 0;
      if (!on_box && !on_wall) {
        EXPECT_EQ(labels[i], kLabelMixedPixel);
      }
      if (labels[i] == 0) {
        EXPECT_TRUE(on_wall);  // surface 0: the wall
      }
      if (labels[i] == 1) {
        EXPECT_TRUE(on_box);
      }
    }
    if (probability == 0.0) {
      EXPECT_EQ(floating, 0u);
    } else {
      EXPECT_GT(floating, 10u);   // the box's upper and lower edge in every fan that sees it
      EXPECT_LT(floating, 200u);  // and only there
    }
  }
}

Sr4000Options Sr(LowAmplitudeMode mode, double min_amplitude = 0.004) {
  Sr4000Options o;
  o.low_amplitude = mode;
  o.min_amplitude = min_amplitude;
  o.mixed_pixel_probability = 0.0;
  return o;
}

TEST(Sr4000Test, HasTheSr4000ImageAndFieldOfView) {
  const auto sensor = MakeSr4000();
  ASSERT_EQ(sensor->directions().size(), 176u * 144u);
  const Eigen::Vector3f left = sensor->directions()[72 * 176];  // row 72, column 0
  const Eigen::Vector3f right = sensor->directions()[72 * 176 + 175];
  const double hfov = std::atan2(left.y(), left.x()) - std::atan2(right.y(), right.x());
  EXPECT_NEAR(hfov * 180.0 / M_PI, 43.6 * 175.0 / 176.0, 0.3);
  EXPECT_EQ(sensor->default_extrinsic().translation, Eigen::Vector3d(-0.77, 0.0, 1.4));
}

TEST(Sr4000Test, NoiseFollowsTheAmplitudeModel) {
  const Sr4000Options o = Sr(LowAmplitudeMode::kDrop);
  const auto sensor = MakeSr4000(o);
  for (const float distance : {1.5f, 4.0f}) {
    const Cast c = CastAgainst({WallAt(distance)}, *sensor, 0.8f);
    std::mt19937_64 rng(13);
    const core::PointCloud cloud = sensor->Measure(c.hits, c.reflectivity, &rng);
    ASSERT_EQ(cloud.size(), c.hits.size());  // all above the amplitude threshold, in order
    std::vector<double> z;                   // normalised errors
    std::vector<double> raw;
    for (size_t i = 0; i < cloud.size(); ++i) {
      const RayHit& h = c.hits[i];
      const double amplitude = 0.8 * h.cos_incidence / (h.range_m * h.range_m);
      const double sigma =
          std::min(o.sigma_max_m, o.sigma_ref_m * std::sqrt(o.amplitude_ref / amplitude));
      raw.push_back(cloud.points[i].norm() - h.range_m);
      z.push_back(raw.back() / sigma);
    }
    const Stats sz = Compute(z);
    EXPECT_NEAR(sz.mean, 0.0, 0.02) << distance;
    EXPECT_NEAR(sz.sigma, 1.0, 0.02) << distance;
    // Centre-pixel σ: 5 mm · sqrt(0.25 / (0.8 / d²)) = 5.3 mm at 1.5 m, 14 mm at 4 m.
    const double centre_sigma = 0.005 * std::sqrt(0.25 * distance * distance / 0.8);
    EXPECT_GT(Compute(raw).sigma, centre_sigma) << distance;  // off-axis is noisier
    EXPECT_LT(Compute(raw).sigma, 1.3 * centre_sigma) << distance;
  }
}

TEST(Sr4000Test, RangesBeyondTheAmbiguityRangeWrapAround) {
  // A bright wall at 12 m, with the amplitude threshold low enough to keep it: seen at 2 m.
  const auto sensor = MakeSr4000(Sr(LowAmplitudeMode::kDrop, 0.001));
  const Cast c = CastAgainst({WallAt(12.0f)}, *sensor, 1.0f);
  std::mt19937_64 rng(17);
  const core::PointCloud cloud = sensor->Measure(c.hits, c.reflectivity, &rng);
  ASSERT_EQ(cloud.size(), c.hits.size());
  for (size_t i = 0; i < cloud.size(); ++i) {
    const double wrapped = std::fmod(static_cast<double>(c.hits[i].range_m), 10.0);
    EXPECT_NEAR(cloud.points[i].norm(), wrapped, 0.25) << i;  // σ <= 4 cm here
    EXPECT_LT(cloud.points[i].norm(), 3.7f);                  // 13.45 m at the corners
  }
}

TEST(Sr4000Test, LowAmplitudePixelsAreDroppedExactlyWhereTheModelSays) {
  // Wall at 11.5 m, ρ 0.6: a = 0.6·cos³/11.5², so pixels within ~16.5° of the axis (a >= 0.004)
  // are kept and the periphery is not.
  const Sr4000Options o = Sr(LowAmplitudeMode::kDrop);
  const auto sensor = MakeSr4000(o);
  const Cast c = CastAgainst({WallAt(11.5f)}, *sensor, 0.6f);
  size_t expected = 0;
  for (const RayHit& h : c.hits) {
    expected += 0.6 * h.cos_incidence / (h.range_m * h.range_m) >= o.min_amplitude ? 1 : 0;
  }
  std::mt19937_64 rng(19);
  const core::PointCloud cloud = sensor->Measure(c.hits, c.reflectivity, &rng);
  EXPECT_EQ(cloud.size(), expected);
  EXPECT_GT(expected, 1000u);
  EXPECT_LT(expected, c.hits.size() * 8 / 10);
  EXPECT_GT(expected, c.hits.size() * 2 / 10);
  // Kept pixels have cos >= 0.959, so r <= 12.0 m: wrapped to at most 2.0 m.
  for (const Eigen::Vector3f& p : cloud.points) EXPECT_LT(p.norm(), 2.2f);
}

TEST(Sr4000Test, LowAmplitudePixelsBecomeANoiseConeFromTheOrigin) {
  // Wall at 14 m, ρ 0.6: a = 0.003 < 0.004 everywhere.
  const Cast drop_cast = CastAgainst({WallAt(14.0f)}, *MakeSr4000(), 0.6f);
  std::mt19937_64 rng(23);
  EXPECT_EQ(MakeSr4000(Sr(LowAmplitudeMode::kDrop))
                ->Measure(drop_cast.hits, drop_cast.reflectivity, &rng)
                .size(),
            0u);
  const auto sensor = MakeSr4000(Sr(LowAmplitudeMode::kNoise));
  std::vector<int32_t> labels;
  const core::PointCloud cloud =
      sensor->Measure(drop_cast.hits, drop_cast.reflectivity, &rng, &labels);
  ASSERT_EQ(labels.size(), cloud.size());
  for (const int32_t label : labels) ASSERT_EQ(label, kLabelNoise);
  EXPECT_GT(cloud.size(), 0.99 * drop_cast.hits.size());
  std::vector<double> ranges;
  for (size_t i = 0; i < cloud.size(); ++i) {
    ranges.push_back(cloud.points[i].norm());
    EXPECT_LE(ranges.back(), 1.5 + 1e-4);
  }
  const Stats s = Compute(ranges);  // uniform on (0, 1.5): mean 0.75, σ 0.433
  EXPECT_NEAR(s.mean, 0.75, 0.01);
  EXPECT_NEAR(s.sigma, 1.5 / std::sqrt(12.0), 0.01);
  // Every noise point lies on its pixel's ray: cloud point i is along direction i here.
  for (size_t i = 0; i < cloud.size(); i += 997) {
    EXPECT_GT(cloud.points[i].normalized().dot(sensor->directions()[i]), 0.99999f);
  }
}

}  // namespace
}  // namespace hybridmap::sim
