// `hybridmap eval ate`: trajectory error of an estimate against ground truth (both TUM), so users
// can score their own set-ups on the simulator the way the tests do.
#include <algorithm>
#include <iostream>
#include <map>
#include <memory>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "cli/cli_common.h"
#include "cli/commands.h"
#include "io/scan_io.h"
#include "mapping/geometry/ate.h"

namespace hybridmap::cli {
namespace {

struct EvalArgs {
  std::string estimate;
  std::string truth;
  std::string baseline;
  bool json = false;
};

std::vector<core::Pose> ReadPoses(const std::string& path, std::vector<int64_t>* stamps) {
  absl::StatusOr<std::vector<io::StampedPose>> poses = io::ReadTumFile(path);
  if (!poses.ok()) Fail(poses.status(), kExitBadArguments);
  std::vector<core::Pose> out;
  for (const io::StampedPose& p : *poses) {
    out.push_back(p.pose);
    if (stamps != nullptr) stamps->push_back(p.stamp_ns);
  }
  return out;
}

// Every pose of `path` against the ground-truth pose of its time stamp. A stamp may appear more
// than once (a session with a planar laser has the laser scan's and the 3D scan's pose at each
// stamp: both are map <- base there, both are scored); every ground-truth stamp must appear.
mapping::TrajectoryError Score(const std::string& path, const std::vector<core::Pose>& truth,
                               const std::vector<int64_t>& truth_stamps) {
  std::map<int64_t, size_t> truth_at;
  for (size_t i = 0; i < truth_stamps.size(); ++i) {
    if (!truth_at.emplace(truth_stamps[i], i).second) {
      Fail(absl::InvalidArgumentError(
               absl::StrCat("the ground truth has time stamp ", truth_stamps[i], " twice")),
           kExitBadArguments);
    }
  }
  std::vector<int64_t> stamps;
  const std::vector<core::Pose> estimate = ReadPoses(path, &stamps);
  std::vector<core::Pose> matched;
  std::vector<bool> covered(truth.size(), false);
  matched.reserve(estimate.size());
  for (size_t i = 0; i < estimate.size(); ++i) {
    auto it = truth_at.find(stamps[i]);
    if (it == truth_at.end()) {
      Fail(absl::InvalidArgumentError(absl::StrCat(
               path, ": pose ", i + 1, " has time stamp ", stamps[i],
               ", which the ground truth does not have; both must list the same scans")),
           kExitBadArguments);
    }
    matched.push_back(truth[it->second]);
    covered[it->second] = true;
  }
  const size_t missing = std::count(covered.begin(), covered.end(), false);
  if (missing > 0) {
    Fail(absl::InvalidArgumentError(absl::StrCat(path, ": ", missing, " of the ground truth's ",
                                                 truth.size(), " time stamps have no pose")),
         kExitBadArguments);
  }
  absl::StatusOr<mapping::TrajectoryError> e = mapping::ComputeTrajectoryError(estimate, matched);
  if (!e.ok()) Fail(e.status(), kExitBadArguments);
  return *e;
}

nlohmann::json ToJson(const mapping::TrajectoryError& e) {
  return {{"poses", e.count},
          {"ate_rmse_m", e.ate_rmse_m},
          {"max_translation_m", e.max_translation_m},
          {"rotation_rmse_deg", e.rotation_rmse_deg},
          {"max_rotation_deg", e.max_rotation_deg}};
}

void RunEval(const EvalArgs& args) {
  std::vector<int64_t> truth_stamps;
  const std::vector<core::Pose> truth = ReadPoses(args.truth, &truth_stamps);
  const mapping::TrajectoryError est = Score(args.estimate, truth, truth_stamps);
  nlohmann::json json = {{"estimate", ToJson(est)}};
  std::string text = absl::StrFormat(
      "estimate  ATE RMSE %.4f m (max %.4f m), rotation RMSE %.3f deg (max %.3f deg), %d poses\n",
      est.ate_rmse_m, est.max_translation_m, est.rotation_rmse_deg, est.max_rotation_deg,
      est.count);
  if (!args.baseline.empty()) {
    const mapping::TrajectoryError base = Score(args.baseline, truth, truth_stamps);
    json["baseline"] = ToJson(base);
    text += absl::StrFormat(
        "baseline  ATE RMSE %.4f m (max %.4f m), rotation RMSE %.3f deg (max %.3f deg)\n"
        "ratio     estimate / baseline ATE = %.3f\n",
        base.ate_rmse_m, base.max_translation_m, base.rotation_rmse_deg, base.max_rotation_deg,
        base.ate_rmse_m > 0 ? est.ate_rmse_m / base.ate_rmse_m : 0.0);
  }
  std::cout << (args.json ? json.dump(2) + "\n" : text);
}

}  // namespace

void AddEvalCommand(CLI::App& app) {
  auto args = std::make_shared<EvalArgs>();
  CLI::App* eval = app.add_subcommand("eval", "score results against ground truth");
  eval->require_subcommand(1);
  CLI::App* ate = eval->add_subcommand(
      "ate",
      "trajectory error (no alignment: the map frame is the ground-truth frame); each estimate "
      "pose is scored against the ground truth at its time stamp");
  ate->add_option("estimate", args->estimate, "TUM file, e.g. from `hybridmap map trajectory`")
      ->required();
  ate->add_option("truth", args->truth, "TUM ground truth, e.g. a simulated run's groundtruth.txt")
      ->required();
  ate->add_option("--baseline", args->baseline, "a second estimate to compare, e.g. poses.txt");
  ate->add_flag("--json", args->json, "print JSON");
  ate->callback([args] { RunEval(*args); });
}

}  // namespace hybridmap::cli
