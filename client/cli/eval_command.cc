// `hybridmap eval ate`: trajectory error of an estimate against ground truth (both TUM), so users
// can score their own set-ups on the simulator the way the tests do.
#include <iostream>
#include <memory>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "client/cli/cli_common.h"
#include "client/cli/commands.h"
#include "io/scan_io.h"
#include "server/mapping/ate.h"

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

mapping::TrajectoryError Score(const std::string& path, const std::vector<core::Pose>& truth,
                               const std::vector<int64_t>& truth_stamps) {
  std::vector<int64_t> stamps;
  const std::vector<core::Pose> estimate = ReadPoses(path, &stamps);
  if (stamps != truth_stamps) {
    Fail(absl::InvalidArgumentError(absl::StrCat(
             path, ": its time stamps are not those of the ground truth (", stamps.size(), " vs ",
             truth_stamps.size(), " poses); both must list the same scans in the same order")),
         kExitBadArguments);
  }
  absl::StatusOr<mapping::TrajectoryError> e = mapping::ComputeTrajectoryError(estimate, truth);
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
      "ate", "trajectory error (no alignment: the map frame is the ground-truth frame)");
  ate->add_option("estimate", args->estimate, "TUM file, e.g. from `hybridmap map trajectory`")
      ->required();
  ate->add_option("truth", args->truth, "TUM ground truth, e.g. a simulated run's groundtruth.txt")
      ->required();
  ate->add_option("--baseline", args->baseline, "a second estimate to compare, e.g. poses.txt");
  ate->add_flag("--json", args->json, "print JSON");
  ate->callback([args] { RunEval(*args); });
}

}  // namespace hybridmap::cli
