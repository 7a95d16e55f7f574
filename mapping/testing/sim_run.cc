#include "mapping/testing/sim_run.h"

#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstdlib>
#include <map>
#include <memory>
#include <mutex>

#include "absl/strings/str_cat.h"
#include "core/stats.h"
#include "io/scan_io.h"

namespace hybridmap::mapping::testing {
namespace {

using core::Mean;
using core::Median;

}  // namespace

absl::StatusOr<SimRun> LoadRun(const std::string& directory) {
  SimRun run;
  absl::StatusOr<std::vector<std::string>> files = io::ListScanFiles(directory);
  if (!files.ok()) return files.status();
  for (const std::string& file : *files) {
    absl::StatusOr<core::PointCloud> scan = io::ReadScanFile(file);
    if (!scan.ok()) return scan.status();
    run.scans.push_back(*std::move(scan));
  }
  absl::StatusOr<std::vector<io::StampedPose>> odometry = io::ReadTumFile(directory + "/poses.txt");
  if (!odometry.ok()) return odometry.status();
  run.odometry = io::PosesOf(*odometry);
  for (const io::StampedPose& p : *odometry) run.stamps_ns.push_back(p.stamp_ns);
  if (access((directory + "/groundtruth.txt").c_str(), R_OK) == 0) {
    absl::StatusOr<std::vector<io::StampedPose>> truth =
        io::ReadTumFile(directory + "/groundtruth.txt");
    if (!truth.ok()) return truth.status();
    run.truth = io::PosesOf(*truth);
  }
  absl::StatusOr<core::Pose> extrinsic = io::ReadExtrinsicFile(directory + "/extrinsic.txt");
  if (!extrinsic.ok()) return extrinsic.status();
  run.extrinsic = *extrinsic;
  if (run.scans.size() != run.odometry.size() ||
      (!run.truth.empty() && run.truth.size() != run.scans.size())) {
    return absl::InvalidArgumentError(absl::StrCat(directory, ": ", run.scans.size(), " scans, ",
                                                   run.odometry.size(), " poses, ",
                                                   run.truth.size(), " ground-truth poses"));
  }
  const std::string laser_dir = directory + "/laser";
  if (access((laser_dir + "/poses.txt").c_str(), R_OK) == 0) {
    absl::StatusOr<SimRun> laser = LoadRun(laser_dir);
    if (!laser.ok()) return laser.status();
    if (laser->scans.size() != run.scans.size()) {
      return absl::InvalidArgumentError(absl::StrCat(
          laser_dir, ": ", laser->scans.size(), " laser scans for ", run.scans.size(), " scans"));
    }
    run.laser_scans = std::move(laser->scans);
    run.laser_extrinsic = laser->extrinsic;
  }
  return run;
}

std::string FindSimulator(const std::string& default_path) {
  const char* env = std::getenv("HYBRIDMAP_SIM_BINARY");
  const std::string path = env != nullptr && *env != '\0' ? env : default_path;
  return access(path.c_str(), X_OK) == 0 ? path : "";
}

absl::Status Simulate(const std::string& simulator, const std::string& scene,
                      const std::string& sensor, const std::string& out_dir,
                      const std::string& extra_args) {
  const std::string command =
      absl::StrCat("'", simulator, "' simulate --scene '", scene, "' --sensor ", sensor, " --out '",
                   out_dir, "' ", extra_args, " > /dev/null 2>&1");
  if (std::system(command.c_str()) != 0) {
    return absl::InternalError(absl::StrCat("simulator failed: ", command));
  }
  return absl::OkStatus();
}

absl::StatusOr<const SimRun*> CachedSimRun(const std::string& default_simulator,
                                           const std::string& scene, const std::string& sensor,
                                           const std::string& extra_args) {
  static std::mutex* mu = new std::mutex();
  static auto* runs = new std::map<std::string, std::unique_ptr<SimRun>>();
  std::lock_guard<std::mutex> lock(*mu);
  const std::string key = absl::StrCat(scene, "|", sensor, "|", extra_args);
  if (auto it = runs->find(key); it != runs->end()) return it->second.get();
  const std::string simulator = FindSimulator(default_simulator);
  if (simulator.empty()) {
    return absl::NotFoundError(
        "simulator not built: build target hybridmap-sim or set HYBRIDMAP_SIM_BINARY");
  }
  if (access(scene.c_str(), R_OK) != 0) return absl::NotFoundError("scene missing: " + scene);
  const char* tmp = std::getenv("TMPDIR");
  const std::string dir = absl::StrCat(tmp != nullptr && *tmp != '\0' ? tmp : "/tmp",
                                       "/mapping_sim_", sensor, "_", getpid(), "_", runs->size());
  if (absl::Status s = Simulate(simulator, scene, sensor, dir, extra_args); !s.ok()) return s;
  absl::StatusOr<SimRun> run = LoadRun(dir);
  std::system(("rm -rf '" + dir + "'").c_str());
  if (!run.ok()) return run.status();
  auto& slot = (*runs)[key];
  slot = std::make_unique<SimRun>(*std::move(run));
  return slot.get();
}

absl::StatusOr<RunReport> RegisterRun(const SimRun& run, const ScanRegistrarOptions& options) {
  absl::StatusOr<std::unique_ptr<ScanRegistrar>> registrar = ScanRegistrar::Create(options);
  if (!registrar.ok()) return registrar.status();
  RunReport report;
  std::vector<double> pre, submap, reg, insert, total;
  const auto start = std::chrono::steady_clock::now();
  for (size_t i = 0; i < run.scans.size(); ++i) {
    StageTimesMs laser_ms;
    if (i < run.laser_scans.size()) {
      absl::StatusOr<ScanResult> laser =
          (*registrar)
              ->AddPlanarLaserScan(run.laser_scans[i], run.odometry[i], run.laser_extrinsic);
      if (!laser.ok()) return laser.status();
      if (laser->status != ScanStatus::kRegistered) ++report.laser_unregistered;
      laser_ms = laser->times_ms;
    }
    absl::StatusOr<ScanResult> result =
        (*registrar)->AddScan(run.scans[i], run.odometry[i], run.extrinsic);
    if (!result.ok()) return result.status();
    result->times_ms.preprocess += laser_ms.preprocess;
    result->times_ms.registration += laser_ms.registration;
    result->times_ms.insert += laser_ms.insert;
    result->times_ms.total += laser_ms.total;
    result->map_points = core::PointCloud();
    if (result->status != ScanStatus::kRegistered) ++report.unregistered;
    if (i > 0) {
      pre.push_back(result->times_ms.preprocess);
      submap.push_back(result->times_ms.submap);
      reg.push_back(result->times_ms.registration);
      insert.push_back(result->times_ms.insert);
      total.push_back(result->times_ms.total);
    }
    report.estimate.push_back(result->pose);
    report.results.push_back(*std::move(result));
  }
  const double seconds =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  report.scans_per_s = seconds > 0 ? static_cast<double>(run.scans.size()) / seconds : 0.0;
  report.median_ms = {Median(pre), Median(submap), Median(reg), Median(insert), Median(total)};
  report.mean_ms = {Mean(pre), Mean(submap), Mean(reg), Mean(insert), Mean(total)};
  if (!run.truth.empty()) {
    absl::StatusOr<TrajectoryError> registered = ComputeTrajectoryError(report.estimate, run.truth);
    if (!registered.ok()) return registered.status();
    report.registered = *registered;
    report.odometry = *ComputeTrajectoryError(run.odometry, run.truth);
  }
  return report;
}

}  // namespace hybridmap::mapping::testing
