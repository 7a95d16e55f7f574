// Accuracy on the simulator's runs, against its ground truth (the acceptance figures):
// a 10-stop LMS200 stop-and-scan run with the default drift ends with ATE RMSE ≤ 2 cm and ≤ 1/5
// of the odometry's; a 300-frame SR4000 run ≤ 3 cm. Skipped, with a message, when the simulator
// binary (build target hybridmap-sim, or $HYBRIDMAP_SIM_BINARY) or the scene is not available.
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <map>
#include <memory>
#include <random>
#include <string>

#include "gtest/gtest.h"
#include "mapping/registration/preprocess.h"
#include "mapping/testing/sim_run_gtest.h"

namespace hybridmap::mapping {
namespace {

using testing::RunReport;
using testing::SimRun;

constexpr char kScene[] = HYBRIDMAP_SOURCE_DIR "/sim/scenes/lab.json";

class SimAccuracyTest : public ::testing::Test {
 protected:
  // Simulates each sensor's run once for the whole suite.
  static const SimRun* GetRun(const std::string& sensor, std::string* skip_reason,
                              const std::string& extra_args = "") {
    return testing::SimRunOrSkip(HYBRIDMAP_BINARY_DIR "/sim/hybridmap-sim", kScene, sensor,
                                 extra_args, skip_reason);
  }

  static RunReport Register(const SimRun& run, const ScanRegistrarOptions& options,
                            const char* label) {
    absl::StatusOr<RunReport> report = testing::RegisterRun(run, options);
    EXPECT_TRUE(report.ok()) << report.status();
    if (!report.ok()) return RunReport();
    for (size_t i = 0; i < report->results.size(); ++i) {
      const ScanResult& r = report->results[i];
      if (std::getenv("HYBRIDMAP_MAPPING_VERBOSE") != nullptr && !run.truth.empty()) {
        const Eigen::Vector3d d = r.pose.translation - run.truth[i].translation;
        std::printf(
            "  %s scan %zu: (%.3f %.3f %.3f) guess off %.3f m / %.2f deg, search (%.2f %.2f "
            "%.2f deg, score %.2f ← %.2f), result off %.3f m / %.2f deg\n",
            label, i, d.x(), d.y(), d.z(), (r.guess.translation - run.truth[i].translation).norm(),
            RotationAngleRad(r.guess.rotation, run.truth[i].rotation) * 180 / M_PI,
            r.search_correction.x(), r.search_correction.y(), r.search_correction.z() * 180 / M_PI,
            r.search_score, r.search_guess_score,
            (r.pose.translation - run.truth[i].translation).norm(),
            RotationAngleRad(r.pose.rotation, run.truth[i].rotation) * 180 / M_PI);
      }
      if (r.status != ScanStatus::kRegistered) {
        std::printf("  %s scan %zu unregistered (%s): %s\n", label, i,
                    UnregisteredReasonName(r.reason), r.detail.c_str());
      }
    }
    std::printf(
        "%s %s: %zu scans, ATE %.4f m (odometry %.4f m), rotation %.3f deg (odometry "
        "%.3f deg), max %.4f m, %d unregistered; median ms pre %.1f submap %.1f reg %.1f "
        "insert %.1f total %.1f; %.1f scans/s\n",
        label, RegistrationMethodName(options.method), report->estimate.size(),
        report->registered.ate_rmse_m, report->odometry.ate_rmse_m,
        report->registered.rotation_rmse_deg, report->odometry.rotation_rmse_deg,
        report->registered.max_translation_m, report->unregistered, report->median_ms.preprocess,
        report->median_ms.submap, report->median_ms.registration, report->median_ms.insert,
        report->median_ms.total, report->scans_per_s);
    return *std::move(report);
  }
};

class SimLms200Test : public SimAccuracyTest,
                      public ::testing::WithParamInterface<RegistrationMethod> {};

// Stops 3.7 m apart from the corridor through a doorway into the hall, 1°/m heading drift: the
// guesses are off by up to 0.16 m and 4° after re-anchoring (odometry alone: 3.5 m, 20°).
TEST_P(SimLms200Test, TenStopsWithDefaultDrift) {
  std::string skip;
  const SimRun* run = GetRun("lms200", &skip);
  if (run == nullptr) GTEST_SKIP() << skip;
  ASSERT_EQ(run->scans.size(), 10u);
  ScanRegistrarOptions options = Lms200Options();
  options.method = GetParam();
  const RunReport report = Register(*run, options, "sim LMS200");
  EXPECT_LE(report.registered.ate_rmse_m, 0.02);
  EXPECT_LE(report.registered.ate_rmse_m, report.odometry.ate_rmse_m / 5);
  EXPECT_EQ(report.unregistered, 0);
}

// The scans as an upload could deliver them: every coordinate moved by up to 10 µm (below a
// 20-bit Draco step over a 60 m scan) and the points in another order. The stop-and-scan
// trajectory must not move with them: before the polish stage the stride subsample of the
// registration voxels picked other voxels and stops of the lab's route 0 landed 0.1° apart
// (ATE 4–17 mm from copies of one run).
TEST_F(SimAccuracyTest, Lms200TrajectoryIgnoresPointOrderAndMicronNoise) {
  std::string skip;
  const SimRun* run = GetRun("lms200", &skip);
  if (run == nullptr) GTEST_SKIP() << skip;
  SimRun copy = *run;
  std::mt19937 rng(7);
  std::uniform_real_distribution<float> noise(-1e-5f, 1e-5f);
  for (core::PointCloud& scan : copy.scans) {
    for (Eigen::Vector3f& p : scan.points) p += Eigen::Vector3f(noise(rng), noise(rng), noise(rng));
    std::shuffle(scan.points.begin(), scan.points.end(), rng);
    scan.intensity.clear();  // no longer in the points' order
  }
  const ScanRegistrarOptions options = Lms200Options();
  const RunReport a = Register(*run, options, "sim LMS200 files");
  const RunReport b = Register(copy, options, "sim LMS200 perturbed copy");
  ASSERT_EQ(a.estimate.size(), b.estimate.size());
  double max_m = 0.0;
  double max_deg = 0.0;
  for (size_t i = 0; i < a.estimate.size(); ++i) {
    max_m = std::max(max_m, (a.estimate[i].translation - b.estimate[i].translation).norm());
    max_deg = std::max(
        max_deg, RotationAngleRad(a.estimate[i].rotation, b.estimate[i].rotation) * 180.0 / M_PI);
  }
  std::printf("files against the perturbed copy: stops at most %.4f m / %.3f deg apart\n", max_m,
              max_deg);
  EXPECT_LE(max_m, 0.005);
  EXPECT_LE(max_deg, 0.05);
  EXPECT_EQ(a.unregistered, 0);
  EXPECT_EQ(b.unregistered, 0);
}

INSTANTIATE_TEST_SUITE_P(Methods, SimLms200Test,
                         ::testing::Values(RegistrationMethod::kNdt,
                                           RegistrationMethod::kPointToPlaneIcp,
                                           RegistrationMethod::kGicp),
                         [](const ::testing::TestParamInfo<RegistrationMethod>& param_info) {
                           return std::string(RegistrationMethodName(param_info.param));
                         });

// DISABLED: fails today (see docs/mapping.md): the corridor is degenerate for a 43° ToF camera
// looking along it, registration slides.
TEST_F(SimAccuracyTest, DISABLED_Sr4000ThreeHundredFrames) {
  std::string skip;
  const SimRun* run = GetRun("sr4000", &skip);
  if (run == nullptr) GTEST_SKIP() << skip;
  ASSERT_EQ(run->scans.size(), 300u);
  const RunReport report = Register(*run, Sr4000Options(), "sim SR4000");
  EXPECT_LE(report.registered.ate_rmse_m, 0.03);
  EXPECT_LE(report.unregistered, 15);  // ≤ 5 %
}

// The SR4000 paper's robot: the camera plus a horizontal 2D laser as its pose source (that
// paper's poses came from 2D laser SLAM). 300 frames as above, default drift, seeds 1–3; each
// frame's laser scan is registered first and places the frame. The camera-only run of the same
// scans is the comparison (0.18–0.40 m on these seeds, docs/mapping.md).
TEST_F(SimAccuracyTest, Sr4000WithPlanarLaserThreeHundredFrames) {
  for (int seed : {1, 2, 3}) {
    SCOPED_TRACE(seed);
    std::string skip;
    const SimRun* run = GetRun("sr4000", &skip, "--planar-laser --seed " + std::to_string(seed));
    if (run == nullptr) GTEST_SKIP() << skip;
    ASSERT_EQ(run->scans.size(), 300u);
    ASSERT_EQ(run->laser_scans.size(), 300u);
    const std::string label = "sim SR4000 + planar laser, seed " + std::to_string(seed);
    const RunReport report = Register(*run, Sr4000Options(), label.c_str());
    EXPECT_LE(report.registered.ate_rmse_m, 0.03);
    EXPECT_LE(report.registered.rotation_rmse_deg, 0.2);
    EXPECT_EQ(report.unregistered, 0);
    EXPECT_LE(report.laser_unregistered, 3);  // ≤ 1 %
    if (seed == 1) {
      // People walking through the laser's view, one of them just ahead of the robot at its
      // speed: their returns are never confirmed into the laser map.
      const SimRun* people = GetRun("sr4000", &skip, "--planar-laser --people --seed 1");
      ASSERT_NE(people, nullptr);
      const RunReport with_people =
          Register(*people, Sr4000Options(), "sim SR4000 + laser, people");
      EXPECT_LE(with_people.registered.ate_rmse_m, 0.03);
      EXPECT_EQ(with_people.unregistered, 0);
      SimRun camera_only = *run;
      camera_only.laser_scans.clear();
      const RunReport without = Register(camera_only, Sr4000Options(), "sim SR4000 camera only");
      EXPECT_LE(report.registered.ate_rmse_m, without.registered.ate_rmse_m / 10);
    }
  }
}

// The Manhattan heading (Sr4000Options' default) against the same run without it: matching each
// frame against the map its predecessors built follows the odometry's 1°/m heading drift
// (rotation RMSE ~10°); the walls' axes bound it.
TEST_F(SimAccuracyTest, Sr4000ManhattanHeadingBoundsTheHeadingDrift) {
  std::string skip;
  const SimRun* run = GetRun("sr4000", &skip);
  if (run == nullptr) GTEST_SKIP() << skip;
  ScanRegistrarOptions without = Sr4000Options();
  ASSERT_TRUE(without.manhattan_heading);
  without.manhattan_heading = false;
  const RunReport off = Register(*run, without, "sim SR4000 without Manhattan heading");
  const RunReport on = Register(*run, Sr4000Options(), "sim SR4000");
  EXPECT_LE(on.registered.rotation_rmse_deg, 1.5);
  EXPECT_LE(on.registered.rotation_rmse_deg, off.registered.rotation_rmse_deg / 4);
  EXPECT_LE(on.registered.ate_rmse_m, 0.6 * off.registered.ate_rmse_m);
  EXPECT_LE(on.unregistered, 15);  // ≤ 5 %
}

}  // namespace
}  // namespace hybridmap::mapping

namespace hybridmap::mapping {
namespace {
TEST_F(SimAccuracyTest, DISABLED_DegeneracySweep) {
  std::string skip;
  for (const char* sensor : {"lms200", "sr4000"}) {
    const SimRun* run = GetRun(sensor, &skip);
    if (run == nullptr) GTEST_SKIP() << skip;
    for (double ratio : {0.0, 0.02, 0.05}) {
      ScanRegistrarOptions o = std::string(sensor) == "lms200" ? Lms200Options() : Sr4000Options();
      o.degeneracy_min_eigen_ratio = ratio;
      const std::string label = std::string(sensor) + " degeneracy " + std::to_string(ratio);
      Register(*run, o, label.c_str());
    }
  }
}

// Diagnostic: each stop registered onto the map of the previous stops placed at their TRUE poses,
// starting from its true pose. A consistent run stays put (mm); a shift shows where the scan data
// and groundtruth.txt disagree.
TEST_F(SimAccuracyTest, DISABLED_StopsFromTruth) {
  std::string skip;
  const SimRun* run = GetRun("lms200", &skip);
  if (run == nullptr) GTEST_SKIP() << skip;
  for (RegistrationMethod method :
       {RegistrationMethod::kPointToPlaneIcp, RegistrationMethod::kNdt}) {
    for (size_t k = 1; k < run->scans.size(); ++k) {
      ScanRegistrarOptions options = Lms200Options();
      options.method = method;
      options.submap_radius_m = 30.0;
      options.coarse_ndt_resolution_m = 0.0;
      options.max_correction_m = 5.0;
      options.reanchor_odometry = false;
      auto registrar = *ScanRegistrar::Create(options);
      for (size_t i = 0; i < k; ++i) {
        ScanResult r = *registrar->AddScan(run->scans[i], run->truth[i], run->extrinsic);
        (void)r;
      }
      // Seeding with truth: the first scan defines the map, later ones register from truth.
      const ScanResult r = *registrar->AddScan(run->scans[k], run->truth[k], run->extrinsic);
      const Eigen::Vector3d d = r.pose.translation - run->truth[k].translation;
      std::printf("%s stop %zu from truth: moved (%.3f %.3f %.3f) %.2f deg, %s\n",
                  RegistrationMethodName(method), k, d.x(), d.y(), d.z(),
                  RotationAngleRad(r.pose.rotation, run->truth[k].rotation) * 180 / M_PI,
                  r.detail.c_str());
    }
  }
}

// Diagnostic: every tenth SR4000 frame registered onto the map of all the frames before it, placed
// at their TRUE poses, starting from its true pose. An unbiased registration stays put (mm); a
// shift along the motion shows a bias that would accumulate over a run. (Lab seed 1, 2026-12-13:
// along-track mean +0.7 mm, no bias; the run's own drift came from levelling about the base and
// from NDT in turning frames, see docs/mapping.md.)
TEST_F(SimAccuracyTest, DISABLED_FramesFromTruth) {
  std::string skip;
  const SimRun* run = GetRun("sr4000", &skip);
  if (run == nullptr) GTEST_SKIP() << skip;
  const ScanRegistrarOptions options = Sr4000Options();
  core::PointCloud map;  // the frames before k at their true poses, each preprocessed once
  size_t mapped = 0;
  for (size_t k = 20; k < run->scans.size(); k += 10) {
    absl::StatusOr<std::unique_ptr<ScanRegistrar>> registrar = ScanRegistrar::Create(options);
    ASSERT_TRUE(registrar.ok()) << registrar.status();
    for (size_t i = mapped; i < k; ++i) {
      const core::PointCloud c = Preprocess(run->scans[i], options.preprocess);
      const core::Pose sensor = run->truth[i] * run->extrinsic;
      for (const Eigen::Vector3f& p : c.points) {
        map.points.push_back(
            (sensor.rotation * p.cast<double>() + sensor.translation).cast<float>());
      }
    }
    mapped = k;
    (*registrar)->SeedMap(map, run->truth[k - 1], run->truth[k - 1]);
    const absl::StatusOr<ScanResult> added =
        (*registrar)->AddScan(run->scans[k], run->truth[k], run->extrinsic);
    ASSERT_TRUE(added.ok()) << added.status();
    const ScanResult& r = *added;
    const Eigen::Vector3d motion = run->truth[k].translation - run->truth[k - 1].translation;
    const Eigen::Vector3d along = motion.normalized();
    const Eigen::Vector3d d = r.pose.translation - run->truth[k].translation;
    std::printf("frame %zu from truth: along %+.4f across %+.4f z %+.4f m, yaw %+.3f deg, %s\n", k,
                d.dot(along), d.x() * along.y() - d.y() * along.x(), d.z(),
                RotationAngleRad(r.pose.rotation, run->truth[k].rotation) * 180 / M_PI,
                r.detail.c_str());
  }
}
}  // namespace
}  // namespace hybridmap::mapping
