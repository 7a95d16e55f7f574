// Pipeline-only benchmark (not part of ctest): our ScanRegistrar vs the naive PCL baseline
// (SOR on the full scan, VoxelGrid, NDT seeded by raw odometry against the whole map) on the
// same scans; per-stage medians, scans/s, ATE; cost flatness (scan 500 vs scan 10); peak RSS.
//
//   mapping_pipeline_bench [--lms RUN_DIR] [--tof RUN_DIR] [--no-baseline] [--flat-frames N]
//                          [--method ndt|icp|gicp]... [--set option=value]... [--frames N]
//                          [--verbose] [--repeats N] [--exact-odometry] [--json FILE]
// --draco-bits N round-trips every scan through the upload's Draco codec (N position bits), as
// hybridmapd receives it (--draco-keep-order: Draco's sequential coder, quantised but not
// reordered). --shuffle SEED puts every scan's points in a random order; --jitter M moves every
// coordinate by uniform noise in ±M metres (SEED, or 1): copies of one run that registration
// must treat alike (lab route 0: the order changes nothing, 10 µm of noise moved the ATE
// 7 → 17 mm before the polish stage, options.h polish_correspondence_m).
// --exact-odometry registers the runs with their ground truth as the odometry: what is left of
// the ATE then is the registration's own drift (docs/mapping.md, SR4000).
// Without run directories it uses the synthetic room (mapping/testing/synthetic_room.h);
// `none` skips that sensor. --method (repeatable) limits the methods (default: all three).
// Each case prints, per method, our throughput over the baseline's, by wall clock and by process
// CPU time (the CPU ratio depends far less on the other load of a shared machine), each the
// median over --repeats runs of both (default 1). --frames N also shortens the synthetic SR4000
// run (300 frames by default).
// --json FILE writes the figures (per repeat: scans/s by wall clock and CPU time, ATE, ours beside
// the baseline) and each run's per-scan cost as the map grows (bench/bench_json.h), for
// tools/bench_report.py; the text output stays as it is.
#include <sys/resource.h>
#include <time.h>

#include <Eigen/Geometry>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <map>
#include <numeric>
#include <random>
#include <string>
#include <vector>

#include "bench/bench_json.h"
#include "core/draco_codec.h"
#include "core/stats.h"
#include "mapping/baselines/registration_baseline.h"
#include "mapping/geometry/ate.h"
#include "mapping/registration/scan_registrar.h"
#include "mapping/testing/sim_run.h"
#include "mapping/testing/synthetic_room.h"

namespace hybridmap::mapping {
namespace {

using testing::SimRun;

using core::Median;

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

double ProcessCpuSeconds() {
  timespec t{};
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &t);
  return static_cast<double>(t.tv_sec) + 1e-9 * static_cast<double>(t.tv_nsec);
}

struct Throughput {
  double wall_scans_per_s = 0.0;
  double cpu_scans_per_s = 0.0;  // scans per second of process CPU time
  double ate_m = -1.0;
  std::vector<double> scan_ms;  // total per scan, in order (the map grows with each)
};

Throughput BenchOurs(const char* label, const SimRun& run, const ScanRegistrarOptions& options,
                     bool verbose) {
  const double cpu_start = ProcessCpuSeconds();
  absl::StatusOr<testing::RunReport> report = testing::RegisterRun(run, options);
  const double cpu_s = ProcessCpuSeconds() - cpu_start;
  if (!report.ok()) {
    std::printf("%s: %s\n", label, report.status().ToString().c_str());
    return {};
  }
  for (size_t i = 0; verbose && i < report->results.size() && i < run.truth.size(); ++i) {
    const ScanResult& r = report->results[i];
    const Eigen::Vector3d d = r.pose.translation - run.truth[i].translation;
    // Rotation error as roll, pitch, yaw of R_estimate · R_truthᵀ (small angles).
    const Eigen::AngleAxisd e(r.pose.rotation * run.truth[i].rotation.inverse());
    const Eigen::Vector3d rpy = e.axis() * e.angle() * 180 / M_PI;
    std::printf(
        "  scan %zu: error (%.3f %.3f %.3f) m (%.2f %.2f %.2f) deg, guess off %.3f m %.2f deg, "
        "%s%s; ms pre %.1f submap %.1f reg %.1f insert %.1f total %.1f\n",
        i, d.x(), d.y(), d.z(), rpy.x(), rpy.y(), rpy.z(),
        (r.guess.translation - run.truth[i].translation).norm(),
        RotationAngleRad(r.guess.rotation, run.truth[i].rotation) * 180 / M_PI,
        r.status == ScanStatus::kRegistered ? "" : "UNREGISTERED ", r.detail.c_str(),
        r.times_ms.preprocess, r.times_ms.submap, r.times_ms.registration, r.times_ms.insert,
        r.times_ms.total);
  }
  std::printf(
      "%-28s ours/%s   %4zu scans  %6.1f scans/s  median ms: pre %6.1f submap %6.1f "
      "reg %6.1f insert %5.1f total %6.1f  ATE %.4f m rot %.3f deg (odom %.4f m)  "
      "unregistered %d (laser %d)\n%-28s             mean ms: pre %6.1f submap %6.1f reg %6.1f "
      "insert %5.1f "
      "total %6.1f\n",
      label, RegistrationMethodName(options.method), run.scans.size(), report->scans_per_s,
      report->median_ms.preprocess, report->median_ms.submap, report->median_ms.registration,
      report->median_ms.insert, report->median_ms.total, report->registered.ate_rmse_m,
      report->registered.rotation_rmse_deg, report->odometry.ate_rmse_m, report->unregistered,
      report->laser_unregistered, "", report->mean_ms.preprocess, report->mean_ms.submap,
      report->mean_ms.registration, report->mean_ms.insert, report->mean_ms.total);
  Throughput t{report->scans_per_s,
               cpu_s > 0 ? static_cast<double>(run.scans.size()) / cpu_s : 0.0,
               report->registered.ate_rmse_m,
               {}};
  for (const ScanResult& r : report->results) t.scan_ms.push_back(r.times_ms.total);
  return t;
}

Throughput BenchBaseline(const char* label, const SimRun& run, double max_range_m) {
  BaselineOptions options;
  options.max_range_m = max_range_m;
  NaiveBaseline baseline(options);
  std::vector<double> sor, voxel, ndt, insert, total, every_total;
  std::vector<core::Pose> estimate;
  const double cpu_start = ProcessCpuSeconds();
  const auto start = std::chrono::steady_clock::now();
  for (size_t i = 0; i < run.scans.size(); ++i) {
    const BaselineResult r = baseline.AddScan(run.scans[i], run.odometry[i], run.extrinsic);
    estimate.push_back(r.pose);
    every_total.push_back(r.total_ms);
    if (i == 0) continue;
    sor.push_back(r.sor_ms);
    voxel.push_back(r.voxel_ms);
    ndt.push_back(r.ndt_ms);
    insert.push_back(r.insert_ms);
    total.push_back(r.total_ms);
  }
  const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  const double cpu_s = ProcessCpuSeconds() - cpu_start;
  const absl::StatusOr<TrajectoryError> ate = ComputeTrajectoryError(estimate, run.truth);
  std::printf(
      "%-28s baseline    %4zu scans  %6.1f scans/s  median ms: SOR %6.1f voxel %6.1f "
      "NDT %6.1f insert %5.1f total %6.1f  ATE %.4f m rot %.3f deg\n",
      label, run.scans.size(), run.scans.size() / s, Median(sor), Median(voxel), Median(ndt),
      Median(insert), Median(total), ate.ok() ? ate->ate_rmse_m : -1.0,
      ate.ok() ? ate->rotation_rmse_deg : -1.0);
  const double n = static_cast<double>(run.scans.size());
  return {n / s, cpu_s > 0 ? n / cpu_s : 0.0, ate.ok() ? ate->ate_rmse_m : -1.0, every_total};
}

// Median total ms around scan 10 and around scan 500 of one synthetic SR4000 run ({0, 0}: failed).
std::pair<double, double> BenchFlatness(int frames) {
  const SimRun run = SyntheticRun(false, frames);
  absl::StatusOr<testing::RunReport> report = testing::RegisterRun(run, Sr4000Options());
  if (!report.ok() || report->results.size() < 506) return {0.0, 0.0};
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
  return {early, late};
}

// Per method: each repeat's figures, ours and the baseline's of the same repeat.
struct CaseRuns {
  std::map<RegistrationMethod, std::vector<Throughput>> ours;
  std::vector<Throughput> baseline;
};

std::vector<double> Field(const std::vector<Throughput>& runs, double Throughput::*field) {
  std::vector<double> v;
  for (const Throughput& t : runs) v.push_back(t.*field);
  return v;
}

// The figures of one case, and its per-scan cost plot when the run is long enough to show a trend.
void AddCaseToJson(const std::string& label, const CaseRuns& runs, bench::JsonReport* json) {
  const std::string naive = "naive PCL sequence (SOR, VoxelGrid, NDT against the whole map)";
  for (const auto& [method, ours] : runs.ours) {
    const std::string who = label + ", " + RegistrationMethodName(method);
    json->AddFigure(who + ": scans/s by wall clock", "scans/s", true,
                    Field(ours, &Throughput::wall_scans_per_s), naive,
                    Field(runs.baseline, &Throughput::wall_scans_per_s));
    json->AddFigure(who + ": scans/s by process CPU time", "scans/s", true,
                    Field(ours, &Throughput::cpu_scans_per_s), naive,
                    Field(runs.baseline, &Throughput::cpu_scans_per_s));
    json->AddFigure(who + ": ATE", "m", false, Field(ours, &Throughput::ate_m), naive,
                    Field(runs.baseline, &Throughput::ate_m));
  }
  if (runs.baseline.empty() || runs.baseline.front().scan_ms.size() < 20) return;
  const std::string id =
      "registration_cost_" + std::to_string(runs.baseline.front().scan_ms.size());
  bench::PlotAxes axes;
  axes.title = "Per-scan registration cost as the map grows: " + label;
  axes.x_label = "map size: scans registered before this one";
  axes.y_label = "ms per scan (running median of 9)";
  axes.log_y = true;
  axes.smooth = 9;
  json->AddPlot(id, axes);
  auto add = [&](const std::string& line, const std::vector<Throughput>& per_run) {
    std::vector<std::vector<double>> y;
    for (const Throughput& t : per_run) y.push_back(t.scan_ms);
    std::vector<double> x;
    for (size_t i = 0; i < per_run.front().scan_ms.size(); ++i) x.push_back(static_cast<double>(i));
    json->AddLine(id, line, x, y);
  };
  for (const auto& [method, ours] : runs.ours) {
    add(std::string("ours (") + RegistrationMethodName(method) + ")", ours);
  }
  add("naive PCL sequence", runs.baseline);
}

// `--set name=value`: one registration option by its field name (the numeric and boolean ones
// used for tuning), applied over the sensor's defaults.
absl::Status SetOption(const std::string& assignment, ScanRegistrarOptions* o) {
  const size_t eq = assignment.find('=');
  if (eq == std::string::npos) return absl::InvalidArgumentError("--set expects name=value");
  const std::string name = assignment.substr(0, eq);
  const std::string value = assignment.substr(eq + 1);
  const std::map<std::string, double*> doubles = {
      {"registration_leaf_m", &o->registration_leaf_m},
      {"submap_leaf_m", &o->submap_leaf_m},
      {"submap_radius_m", &o->submap_radius_m},
      {"max_correspondence_m", &o->max_correspondence_m},
      {"ndt_resolution_m", &o->ndt_resolution_m},
      {"refine_correspondence_m", &o->refine_correspondence_m},
      {"polish_correspondence_m", &o->polish_correspondence_m},
      {"degeneracy_min_eigen_ratio", &o->degeneracy_min_eigen_ratio},
      {"registration_point_sigma_m", &o->registration_point_sigma_m},
      {"odometry_sigma_per_m", &o->odometry_sigma_per_m},
      {"odometry_yaw_sigma_rad_per_m", &o->odometry_yaw_sigma_rad_per_m},
      {"odometry_min_sigma_m", &o->odometry_min_sigma_m},
      {"odometry_min_sigma_rad", &o->odometry_min_sigma_rad},
      {"odometry_z_sigma_m", &o->odometry_z_sigma_m},
      {"odometry_tilt_sigma_rad", &o->odometry_tilt_sigma_rad},
      {"matcher_min_motion_m", &o->matcher_min_motion_m},
      {"matcher_min_turn_rad", &o->matcher_min_turn_rad},
      {"manhattan_sigma_rad", &o->manhattan_sigma_rad},
      {"manhattan_max_offset_rad", &o->manhattan_max_offset_rad},
      {"min_inlier_ratio", &o->min_inlier_ratio},
      {"max_fitness_rmse_m", &o->max_fitness_rmse_m},
      {"max_correction_m", &o->max_correction_m},
      {"transformation_epsilon", &o->transformation_epsilon},
      {"correlative.window_xy_m", &o->correlative.window_xy_m},
      {"correlative.window_yaw_rad", &o->correlative.window_yaw_rad},
      {"planar_laser.min_spacing_m", &o->planar_laser.min_spacing_m},
      {"planar_laser.confirm_radius_m", &o->planar_laser.confirm_radius_m},
      {"planar_laser.confirm_radius_per_m", &o->planar_laser.confirm_radius_per_m},
      {"planar_laser.keyframe_spacing_m", &o->planar_laser.keyframe_spacing_m},
      {"planar_laser.keyframe_spacing_rad", &o->planar_laser.keyframe_spacing_rad},
      {"planar_laser.normal_radius_m", &o->planar_laser.normal_radius_m},
      {"planar_laser.max_line_ratio", &o->planar_laser.max_line_ratio},
      {"planar_laser.correspondence_m", &o->planar_laser.correspondence_m},
      {"planar_laser.fine_correspondence_m", &o->planar_laser.fine_correspondence_m},
      {"planar_laser.point_sigma_m", &o->planar_laser.point_sigma_m},
      {"planar_laser.min_sigma_m", &o->planar_laser.min_sigma_m},
      {"planar_laser.min_sigma_rad", &o->planar_laser.min_sigma_rad},
      {"planar_laser.match_radius_m", &o->planar_laser.match_radius_m},
  };
  const std::map<std::string, int*> ints = {
      {"max_registration_points", &o->max_registration_points},
      {"max_iterations", &o->max_iterations},
      {"refine_max_iterations", &o->refine_max_iterations},
      {"submap_rebuild_every_scans", &o->submap_rebuild_every_scans},
      {"threads", &o->threads},

      {"planar_laser.normal_neighbours", &o->planar_laser.normal_neighbours},
      {"planar_laser.confirm_scans", &o->planar_laser.confirm_scans},
      {"planar_laser.candidate_lifetime_scans", &o->planar_laser.candidate_lifetime_scans},
  };
  const std::map<std::string, bool*> bools = {
      {"odometry_prior", &o->odometry_prior},
      {"correlative_search", &o->correlative_search},
      {"insert_unregistered", &o->insert_unregistered},
      {"planar_odometry", &o->planar_odometry},
      {"submap_view_cone", &o->submap_view_cone},
      {"manhattan_heading", &o->manhattan_heading},
      {"reanchor_odometry", &o->reanchor_odometry},
      {"follow_planar_laser", &o->follow_planar_laser},
  };
  char* end = nullptr;
  if (auto it = doubles.find(name); it != doubles.end()) {
    *it->second = std::strtod(value.c_str(), &end);
  } else if (auto in = ints.find(name); in != ints.end()) {
    *in->second = static_cast<int>(std::strtol(value.c_str(), &end, 10));
  } else if (auto b = bools.find(name); b != bools.end()) {
    if (value != "true" && value != "false") {
      return absl::InvalidArgumentError("--set " + name + " expects true or false");
    }
    *b->second = value == "true";
    return absl::OkStatus();
  } else {
    return absl::InvalidArgumentError("--set: unknown option " + name);
  }
  if (end == value.c_str() || *end != '\0') {
    return absl::InvalidArgumentError("--set " + name + ": not a number: " + value);
  }
  return absl::OkStatus();
}

int Main(int argc, char** argv) {
  std::string lms_dir;
  std::string tof_dir;
  bool baseline = true;
  int flat_frames = 520;
  std::vector<RegistrationMethod> methods;
  std::vector<std::string> assignments;
  bool verbose = false;
  size_t max_frames = 0;  // 0: all
  int repeats = 1;
  bool exact_odometry = false;
  int draco_bits = 0;  // 0: the files as read
  bool draco_keep_order = false;
  int shuffle_seed = 0;   // 0: the points in the files' order
  double jitter_m = 0.0;  // 0: the files' coordinates
  bool no_laser = false;
  std::string json_path;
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
    } else if (!std::strcmp(argv[i], "--verbose")) {
      verbose = true;
    } else if (!std::strcmp(argv[i], "--frames") && i + 1 < argc) {
      max_frames = static_cast<size_t>(std::atoi(argv[++i]));
    } else if (!std::strcmp(argv[i], "--repeats") && i + 1 < argc) {
      repeats = std::max(1, std::atoi(argv[++i]));
    } else if (!std::strcmp(argv[i], "--set") && i + 1 < argc) {
      assignments.push_back(argv[++i]);
    } else if (!std::strcmp(argv[i], "--exact-odometry")) {
      exact_odometry = true;
    } else if (!std::strcmp(argv[i], "--draco-bits") && i + 1 < argc) {
      draco_bits = std::atoi(argv[++i]);  // scans as hybridmapd receives them
    } else if (!std::strcmp(argv[i], "--draco-keep-order")) {
      draco_keep_order = true;  // Draco's sequential coder: quantised, not reordered
    } else if (!std::strcmp(argv[i], "--shuffle") && i + 1 < argc) {
      shuffle_seed = std::atoi(argv[++i]);  // the points of every scan in a random order
    } else if (!std::strcmp(argv[i], "--jitter") && i + 1 < argc) {
      jitter_m = std::atof(argv[++i]);  // every coordinate moved by uniform noise in ±this
    } else if (!std::strcmp(argv[i], "--no-laser")) {
      no_laser = true;  // ignore a run's laser/ directory
    } else if (!std::strcmp(argv[i], "--json") && i + 1 < argc) {
      json_path = argv[++i];
    } else {
      std::fprintf(stderr,
                   "usage: %s [--lms DIR|none] [--tof DIR|none] [--no-baseline] [--flat-frames N] "
                   "[--method ndt|icp|gicp]... [--set option=value]... [--frames N] [--verbose] "
                   "[--repeats N] [--exact-odometry] [--no-laser] [--draco-bits N] [--json FILE]\n",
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
      const int frames = max_frames > 0 ? static_cast<int>(max_frames) : 300;
      cases.push_back({lms ? "synthetic LMS200 10 stops"
                           : "synthetic SR4000 " + std::to_string(frames) + " frames",
                       SyntheticRun(lms, frames), lms});
      continue;
    }
    absl::StatusOr<SimRun> run = testing::LoadRun(dir);
    if (!run.ok()) {
      std::fprintf(stderr, "%s\n", run.status().ToString().c_str());
      return 1;
    }
    if (exact_odometry) {
      if (run->truth.size() != run->scans.size()) {
        std::fprintf(stderr, "--exact-odometry: %s has no groundtruth.txt for every scan\n",
                     dir.c_str());
        return 1;
      }
      run->odometry = run->truth;
    }
    if (no_laser) run->laser_scans.clear();
    if (draco_bits > 0) {
      // The upload's Draco round trip (hybridmap upload --quantization-bits, default 14): what
      // the daemon registers is the decoded scan, not the file.
      core::DracoEncodeOptions encode;
      encode.quantization_bits = draco_bits;
      encode.preserve_order = draco_keep_order;
      for (core::PointCloud& scan : run->scans) {
        absl::StatusOr<core::EncodedCloud> bytes = core::EncodeDraco(scan, encode);
        absl::StatusOr<core::PointCloud> decoded =
            bytes.ok() ? core::DecodeDraco(bytes->bytes, core::DracoDecodeLimits())
                       : absl::StatusOr<core::PointCloud>(bytes.status());
        if (!decoded.ok()) {
          std::fprintf(stderr, "--draco-bits: %s\n", decoded.status().ToString().c_str());
          return 1;
        }
        scan = *std::move(decoded);
      }
    }
    if (jitter_m > 0.0) {
      std::mt19937 rng(shuffle_seed != 0 ? static_cast<uint32_t>(shuffle_seed) : 1u);
      std::uniform_real_distribution<float> noise(static_cast<float>(-jitter_m),
                                                  static_cast<float>(jitter_m));
      for (core::PointCloud& scan : run->scans) {
        for (Eigen::Vector3f& p : scan.points)
          p += Eigen::Vector3f(noise(rng), noise(rng), noise(rng));
      }
    }
    if (shuffle_seed != 0) {
      std::mt19937 rng(static_cast<uint32_t>(shuffle_seed));
      for (core::PointCloud& scan : run->scans) {
        std::vector<size_t> order(scan.size());
        std::iota(order.begin(), order.end(), size_t{0});
        std::shuffle(order.begin(), order.end(), rng);
        core::PointCloud shuffled;
        for (size_t i : order) {
          shuffled.points.push_back(scan.points[i]);
          if (scan.intensity.size() == scan.size()) shuffled.intensity.push_back(scan.intensity[i]);
        }
        scan = std::move(shuffled);
      }
    }
    if (max_frames > 0 && run->scans.size() > max_frames) {
      run->scans.resize(max_frames);
      run->odometry.resize(max_frames);
      if (!run->laser_scans.empty()) run->laser_scans.resize(max_frames);
      if (!run->truth.empty()) run->truth.resize(max_frames);
    }
    cases.push_back({(lms ? "sim LMS200 " : "sim SR4000 ") + std::to_string(run->scans.size()) +
                         (run->laser_scans.empty() ? "" : " + laser"),
                     *std::move(run), lms});
  }
  bench::JsonReport json("registration", "Registration pipeline against the naive PCL sequence",
                         argc, argv);
  json.SetRuns(repeats);
  std::string work;
  for (const Case& c : cases) {
    // Per method: the ratios of each repeat (ours over the baseline of the same repeat).
    std::map<RegistrationMethod, std::vector<double>> wall_ratio, cpu_ratio;
    CaseRuns case_runs;
    work += (work.empty() ? "" : "; ") + c.label;
    for (int repeat = 0; repeat < repeats; ++repeat) {
      std::map<RegistrationMethod, Throughput> ours;
      for (RegistrationMethod method : methods) {
        ScanRegistrarOptions options = c.lms ? Lms200Options() : Sr4000Options();
        options.method = method;
        for (const std::string& assignment : assignments) {
          if (absl::Status s = SetOption(assignment, &options); !s.ok()) {
            std::fprintf(stderr, "%s\n", s.ToString().c_str());
            return 2;
          }
        }
        ours[method] = BenchOurs(c.label.c_str(), c.run, options, verbose && repeat == 0);
      }
      if (!baseline) continue;
      const Throughput base = BenchBaseline(c.label.c_str(), c.run, c.lms ? 30.0 : 10.0);
      case_runs.baseline.push_back(base);
      for (const auto& [method, t] : ours) case_runs.ours[method].push_back(t);
      for (const auto& [method, t] : ours) {
        if (base.wall_scans_per_s <= 0 || base.cpu_scans_per_s <= 0) continue;
        wall_ratio[method].push_back(t.wall_scans_per_s / base.wall_scans_per_s);
        cpu_ratio[method].push_back(t.cpu_scans_per_s / base.cpu_scans_per_s);
      }
    }
    for (const auto& [method, ratios] : wall_ratio) {
      std::printf(
          "%-28s ours/%s over baseline: %.2fx by wall clock, %.2fx by CPU time (median of %zu)\n",
          c.label.c_str(), RegistrationMethodName(method), Median(ratios),
          Median(cpu_ratio[method]), ratios.size());
    }
    if (baseline) AddCaseToJson(c.label, case_runs, &json);
  }
  if (flat_frames >= 506) {
    std::vector<double> early, late;
    for (int repeat = 0; repeat < (json_path.empty() ? 1 : repeats); ++repeat) {
      const auto [e, l] = BenchFlatness(flat_frames);
      early.push_back(e);
      late.push_back(l);
    }
    json.AddFigure("cost flatness, synthetic SR4000 " + std::to_string(flat_frames) +
                       " frames: median ms per scan around scan 500",
                   "ms", false, late, "the same pipeline around scan 10", early);
    work += "; flatness: synthetic SR4000 " + std::to_string(flat_frames) + " frames";
  }
  json.SetWork(work);
  if (!json.Write(json_path)) return 1;
  rusage usage{};
  getrusage(RUSAGE_SELF, &usage);
  std::printf("peak RSS %.1f MB\n", usage.ru_maxrss / 1024.0);
  return 0;
}

}  // namespace
}  // namespace hybridmap::mapping

int main(int argc, char** argv) { return hybridmap::mapping::Main(argc, argv); }
