// Pipeline-only benchmark (not part of ctest): our ScanRegistrar vs the naive PCL baseline
// (SOR on the full scan, VoxelGrid, NDT seeded by raw odometry against the whole map) on the
// same scans; per-stage medians, scans/s, ATE; cost flatness (scan 500 vs scan 10); peak RSS.
//
//   mapping_pipeline_bench [--lms RUN_DIR] [--tof RUN_DIR] [--no-baseline] [--flat-frames N]
//                          [--method ndt|icp|gicp]...
// Without run directories it uses the synthetic room (server/mapping/testing/synthetic_room.h);
// `none` skips that sensor. --method (repeatable) limits the methods (default: all three).
#include <sys/resource.h>

#include <Eigen/Geometry>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <string>
#include <vector>

#include "server/mapping/ate.h"
#include "server/mapping/baseline.h"
#include "server/mapping/scan_registrar.h"
#include "server/mapping/testing/sim_run.h"
#include "server/mapping/testing/synthetic_room.h"

namespace hybridmap::mapping {
namespace {

using testing::SimRun;

double Median(std::vector<double> v) {
  if (v.empty()) return 0.0;
  std::nth_element(v.begin(), v.begin() + v.size() / 2, v.end());
  return v[v.size() / 2];
}

SimRun SyntheticRun(bool lms, int frames) {
  const testing::Room room = testing::MakeLabRoom();
  SimRun run;
  std::vector<core::Pose> truth;
  if (lms) {
    const double xs[] = {1.8, 2.8, 3.8, 4.8, 5.6, 5.8, 5.0, 4.0, 3.0, 2.2};
    const double ys[] = {1.5, 1.0, 0.9, 1.3, 2.0, 3.0, 3.8, 4.1, 3.7, 3.0};
    for (int i = 0; i < 10; ++i)
      truth.push_back(testing::PlanarPose(xs[i], ys[i], -0.3 + 0.55 * i));
    run.extrinsic.translation = {0.1, 0.0, 0.4};
  } else {
    // 30 Hz, 0.2 m/s forward through the room while panning ±30° (as scan_registrar_test).
    for (int i = 0; i < frames; ++i) {
      const double t = i / 30.0;
      truth.push_back(testing::PlanarPose(1.5 + 0.2 * t, 2.0 + 0.05 * t, 0.5 * std::sin(0.8 * t)));
    }
    run.extrinsic.translation = {0.2, 0.0, 0.8};
    run.extrinsic.rotation = Eigen::Quaterniond(Eigen::AngleAxisd(0.15, Eigen::Vector3d::UnitY()));
  }
  run.truth = truth;
  run.odometry = testing::DriftOdometry(truth, testing::DriftModel());
  const testing::SensorModel model = lms ? testing::Lms200Stop() : testing::Sr4000Frame();
  for (size_t i = 0; i < truth.size(); ++i) {
    run.scans.push_back(
        testing::ScanRoom(room, truth[i] * run.extrinsic, model, static_cast<uint32_t>(i + 1)));
  }
  return run;
}

void BenchOurs(const char* label, const SimRun& run, const ScanRegistrarOptions& options) {
  absl::StatusOr<testing::RunReport> report = testing::RegisterRun(run, options);
  if (!report.ok()) {
    std::printf("%s: %s\n", label, report.status().ToString().c_str());
    return;
  }
  std::printf(
      "%-28s ours/%s   %4zu scans  %6.1f scans/s  median ms: pre %6.1f submap %6.1f "
      "reg %6.1f insert %5.1f total %6.1f  ATE %.4f m rot %.3f deg (odom %.4f m)  "
      "unregistered %d\n",
      label, RegistrationMethodName(options.method), run.scans.size(), report->scans_per_s,
      report->median_ms.preprocess, report->median_ms.submap, report->median_ms.registration,
      report->median_ms.insert, report->median_ms.total, report->registered.ate_rmse_m,
      report->registered.rotation_rmse_deg, report->odometry.ate_rmse_m, report->unregistered);
}

void BenchBaseline(const char* label, const SimRun& run, double max_range_m) {
  BaselineOptions options;
  options.max_range_m = max_range_m;
  NaiveBaseline baseline(options);
  std::vector<double> sor, voxel, ndt, insert, total;
  std::vector<core::Pose> estimate;
  const auto start = std::chrono::steady_clock::now();
  for (size_t i = 0; i < run.scans.size(); ++i) {
    const BaselineResult r = baseline.AddScan(run.scans[i], run.odometry[i], run.extrinsic);
    estimate.push_back(r.pose);
    if (i == 0) continue;
    sor.push_back(r.sor_ms);
    voxel.push_back(r.voxel_ms);
    ndt.push_back(r.ndt_ms);
    insert.push_back(r.insert_ms);
    total.push_back(r.total_ms);
  }
  const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  const absl::StatusOr<TrajectoryError> ate = ComputeTrajectoryError(estimate, run.truth);
  std::printf(
      "%-28s baseline    %4zu scans  %6.1f scans/s  median ms: SOR %6.1f voxel %6.1f "
      "NDT %6.1f insert %5.1f total %6.1f  ATE %.4f m rot %.3f deg\n",
      label, run.scans.size(), run.scans.size() / s, Median(sor), Median(voxel), Median(ndt),
      Median(insert), Median(total), ate.ok() ? ate->ate_rmse_m : -1.0,
      ate.ok() ? ate->rotation_rmse_deg : -1.0);
}

void BenchFlatness(int frames) {
  const SimRun run = SyntheticRun(false, frames);
  absl::StatusOr<testing::RunReport> report = testing::RegisterRun(run, Sr4000Options());
  if (!report.ok() || report->results.size() < 506) return;
  auto window = [&](size_t center) {
    std::vector<double> v;
    for (size_t i = center - 5; i < center + 5; ++i) v.push_back(report->results[i].times_ms.total);
    return Median(v);
  };
  const double early = window(10);
  const double late = window(500);
  std::printf(
      "flatness (synthetic SR4000, %d frames): median total ms around scan 10 %.1f, "
      "around scan 500 %.1f, ratio %.2f (target ≤ 1.3); ATE %.4f m\n",
      frames, early, late, late / early, report->registered.ate_rmse_m);
}

int Main(int argc, char** argv) {
  std::string lms_dir;
  std::string tof_dir;
  bool baseline = true;
  int flat_frames = 520;
  std::vector<RegistrationMethod> methods;
  for (int i = 1; i < argc; ++i) {
    if (!std::strcmp(argv[i], "--lms") && i + 1 < argc)
      lms_dir = argv[++i];
    else if (!std::strcmp(argv[i], "--tof") && i + 1 < argc)
      tof_dir = argv[++i];
    else if (!std::strcmp(argv[i], "--no-baseline"))
      baseline = false;
    else if (!std::strcmp(argv[i], "--flat-frames") && i + 1 < argc)
      flat_frames = std::atoi(argv[++i]);
    else if (!std::strcmp(argv[i], "--method") && i + 1 < argc) {
      absl::StatusOr<RegistrationMethod> method = ParseRegistrationMethod(argv[++i]);
      if (!method.ok()) {
        std::fprintf(stderr, "%s\n", method.status().ToString().c_str());
        return 2;
      }
      methods.push_back(*method);
    } else {
      std::fprintf(stderr,
                   "usage: %s [--lms DIR|none] [--tof DIR|none] [--no-baseline] [--flat-frames N] "
                   "[--method ndt|icp|gicp]...\n",
                   argv[0]);
      return 2;
    }
  }
  if (methods.empty()) {
    methods = {RegistrationMethod::kNdt, RegistrationMethod::kPointToPlaneIcp,
               RegistrationMethod::kGicp};
  }
  struct Case {
    std::string label;
    SimRun run;
    bool lms;
  };
  std::vector<Case> cases;
  for (const auto& [dir, lms] : {std::pair{lms_dir, true}, std::pair{tof_dir, false}}) {
    if (dir == "none") continue;
    if (dir.empty()) {
      cases.push_back({lms ? "synthetic LMS200 10 stops" : "synthetic SR4000 300 frames",
                       SyntheticRun(lms, 300), lms});
      continue;
    }
    absl::StatusOr<SimRun> run = testing::LoadRun(dir);
    if (!run.ok()) {
      std::fprintf(stderr, "%s\n", run.status().ToString().c_str());
      return 1;
    }
    cases.push_back({(lms ? "sim LMS200 " : "sim SR4000 ") + std::to_string(run->scans.size()),
                     *std::move(run), lms});
  }
  for (const Case& c : cases) {
    for (RegistrationMethod method : methods) {
      ScanRegistrarOptions options = c.lms ? Lms200Options() : Sr4000Options();
      options.method = method;
      BenchOurs(c.label.c_str(), c.run, options);
    }
    if (baseline) BenchBaseline(c.label.c_str(), c.run, c.lms ? 30.0 : 10.0);
  }
  if (flat_frames >= 506) BenchFlatness(flat_frames);
  rusage usage{};
  getrusage(RUSAGE_SELF, &usage);
  std::printf("peak RSS %.1f MB\n", usage.ru_maxrss / 1024.0);
  return 0;
}

}  // namespace
}  // namespace hybridmap::mapping

int main(int argc, char** argv) { return hybridmap::mapping::Main(argc, argv); }
