// `hybridmap localize --map M SCAN`: one scan's pose in the map (Query.Localize).
#include <Eigen/Geometry>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <memory>
#include <string>

#include "absl/strings/str_cat.h"
#include "cli/cli_common.h"
#include "cli/commands.h"
#include "client/client.h"
#include "client/scan_uploader.h"
#include "core/draco_codec.h"
#include "io/scan_io.h"

namespace hybridmap::cli {
namespace {

constexpr double kDegPerRad = 180.0 / M_PI;

struct LocalizeArgs {
  std::string server;
  std::string map_id;
  std::string scan;
  int64_t version = 0;
  std::string extrinsic;  // a file (extrinsic.txt) or tx,ty,tz,qx,qy,qz,qw
  std::string guess;      // x,y,yaw_deg
  std::string sigma;      // m,deg
  bool laser = false;
  bool json = false;
  double timeout_s = 30.0;
};

[[noreturn]] void BadArgument(const std::string& message) {
  Fail(absl::InvalidArgumentError(message), kExitBadArguments);
}

core::Pose ExtrinsicArg(const std::string& text) {
  if (text.empty()) return core::Pose::Identity();
  if (std::filesystem::exists(text)) {
    absl::StatusOr<core::Pose> pose = io::ReadExtrinsicFile(text);
    if (!pose.ok()) Fail(pose.status(), kExitBadArguments);
    return *pose;
  }
  double v[7];
  if (!ParseNumbers(text, 7, v)) {
    BadArgument(absl::StrCat("--extrinsic '", text,
                             "' is neither a file nor seven numbers tx,ty,tz,qx,qy,qz,qw"));
  }
  core::Pose pose;
  pose.translation = {v[0], v[1], v[2]};
  pose.rotation = Eigen::Quaterniond(v[6], v[3], v[4], v[5]);
  if (absl::Status s =
          core::ValidatePose(pose.translation, {v[3], v[4], v[5], v[6]}, "--extrinsic");
      !s.ok()) {
    Fail(s, kExitBadArguments);
  }
  return pose;
}

// --guess and --sigma into the query (both or neither).
void GuessArgs(const LocalizeArgs& args, client::LocalizeQuery* query) {
  if (args.guess.empty() != args.sigma.empty()) BadArgument("--guess and --sigma go together");
  if (args.guess.empty()) return;
  double g[3];
  double s[2];
  if (!ParseNumbers(args.guess, 3, g)) {
    BadArgument(absl::StrCat("--guess '", args.guess, "' must be X,Y,YAW_DEG (metres, degrees)"));
  }
  if (!ParseNumbers(args.sigma, 2, s) || !(s[0] > 0.0) || !(s[1] > 0.0)) {
    BadArgument(absl::StrCat("--sigma '", args.sigma, "' must be two positive numbers M,DEG"));
  }
  core::Pose guess;
  guess.translation = {g[0], g[1], 0.0};
  guess.rotation = Eigen::AngleAxisd(g[2] / kDegPerRad, Eigen::Vector3d::UnitZ());
  query->guess = guess;
  query->sigma_xy_m = s[0];
  query->sigma_yaw_rad = s[1] / kDegPerRad;
}

void PrintResult(const client::LocalizeResult& r, bool json) {
  const Eigen::Matrix3d rot = r.pose.rotation.toRotationMatrix();
  const double yaw_deg = std::atan2(rot(1, 0), rot(0, 0)) * kDegPerRad;
  const Eigen::Matrix3d& c = r.covariance;
  if (json) {
    std::printf(
        "{\"map_id\": \"%s\", \"version\": %lld, \"x\": %.4f, \"y\": %.4f, \"yaw_deg\": %.3f, "
        "\"score\": %.4f, \"runner_up_score\": %.4f, \"unique\": %s, \"covariance\": [%g, %g, %g, "
        "%g, %g, %g, %g, %g, %g], \"search_ms\": %.1f, \"grid_ms\": %.1f, \"grid_built\": %s}\n",
        r.map_id.c_str(), static_cast<long long>(r.version), r.pose.translation.x(),
        r.pose.translation.y(), yaw_deg, r.score, r.runner_up_score, r.unique ? "true" : "false",
        c(0, 0), c(0, 1), c(0, 2), c(1, 0), c(1, 1), c(1, 2), c(2, 0), c(2, 1), c(2, 2),
        r.search_ms, r.grid_ms, r.grid_built ? "true" : "false");
    return;
  }
  std::printf("map %s version %lld\n", r.map_id.c_str(), static_cast<long long>(r.version));
  std::printf("pose x %.3f m  y %.3f m  yaw %.2f deg\n", r.pose.translation.x(),
              r.pose.translation.y(), yaw_deg);
  std::printf("score %.3f  runner-up %.3f  unique %s\n", r.score, r.runner_up_score,
              r.unique ? "yes" : "no");
  std::printf(
      "sigma x %.3f m  y %.3f m  yaw %.2f deg (covariance row-major: %g %g %g / %g %g %g "
      "/ %g %g %g)\n",
      std::sqrt(c(0, 0)), std::sqrt(c(1, 1)), std::sqrt(c(2, 2)) * kDegPerRad, c(0, 0), c(0, 1),
      c(0, 2), c(1, 0), c(1, 1), c(1, 2), c(2, 0), c(2, 1), c(2, 2));
  std::printf("search %.1f ms, grid %.1f ms (%s)\n", r.search_ms, r.grid_ms,
              r.grid_built ? "built" : "cached");
}

void Localize(const LocalizeArgs& args) {
  if (absl::Status s = CheckId("map", args.map_id, false); !s.ok()) Fail(s, kExitBadArguments);
  client::LocalizeQuery query;
  query.map_id = args.map_id;
  query.version = args.version;
  query.sensor_kind =
      args.laser ? client::SensorKind::kLidar2dPlanar : client::SensorKind::kLidar2dRotating;
  query.extrinsic = ExtrinsicArg(args.extrinsic);
  GuessArgs(args, &query);
  absl::StatusOr<core::PointCloud> cloud = io::ReadScanFile(args.scan);
  if (!cloud.ok()) Fail(cloud.status(), kExitBadArguments);
  core::DracoEncodeOptions encode;
  if (args.laser) encode.quantization_bits = client::kDefaultPlanarLaserQuantizationBits;
  absl::StatusOr<core::EncodedCloud> encoded = core::EncodeDraco(*cloud, encode);
  if (!encoded.ok()) Fail(encoded.status(), kExitBadArguments);
  query.scan = std::move(*encoded);
  client::ClientOptions options;
  options.deadline = std::chrono::milliseconds(static_cast<int64_t>(args.timeout_s * 1000.0));
  client::Client client(client::CreateChannel(args.server), options);
  absl::StatusOr<client::LocalizeResult> result = client.Localize(query);
  if (!result.ok()) Fail(result.status(), kExitFailure);
  PrintResult(*result, args.json);
}

}  // namespace

void AddLocalizeCommand(CLI::App& app) {
  auto args = std::make_shared<LocalizeArgs>();
  CLI::App* cmd = app.add_subcommand(
      "localize", "where in the map a scan was taken (global search in the plane)");
  AddServerOption(*cmd, &args->server);
  cmd->add_option("--map", args->map_id, "map id")->required();
  cmd->add_option("scan", args->scan, "scan file (.pcd or .ply, sensor frame, metres)")
      ->required()
      ->check(CLI::ExistingFile);
  cmd->add_option("--version", args->version, "map version (0: latest)")
      ->check(CLI::NonNegativeNumber);
  cmd->add_option("--extrinsic", args->extrinsic,
                  "base<-sensor: an extrinsic.txt or tx,ty,tz,qx,qy,qz,qw (default identity)");
  cmd->add_option("--guess", args->guess, "X,Y,YAW_DEG: search only around it (with --sigma)");
  cmd->add_option("--sigma", args->sigma, "M,DEG: the guess's sigma; the window is 3 sigma");
  cmd->add_flag("--laser", args->laser,
                "the scan is a fixed horizontal 2D laser's (every return is structure)");
  cmd->add_flag("--json", args->json, "print JSON");
  cmd->add_option("--timeout", args->timeout_s,
                  "seconds the call may take (a large map's first call builds its grid)")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  cmd->callback([args] { Localize(*args); });
}

}  // namespace hybridmap::cli
