#include "cli/run_directory.h"

#include <openssl/sha.h>
#include <unistd.h>

#include <filesystem>
#include <utility>

#include "absl/strings/escaping.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "core/file_io.h"

namespace hybridmap::cli {
namespace {

namespace fs = std::filesystem;

inline constexpr char kPosesFile[] = "poses.txt";
inline constexpr char kExtrinsicFile[] = "extrinsic.txt";

struct SensorRun {
  std::vector<std::string> files;
  std::vector<io::StampedPose> poses;
  core::Pose extrinsic;
};

// One sensor's scans, poses and extrinsic. `extrinsic_required`: a missing extrinsic.txt is an
// error instead of the identity.
absl::StatusOr<SensorRun> ReadSensorRun(const fs::path& dir, bool extrinsic_required) {
  SensorRun run;
  absl::StatusOr<std::vector<std::string>> files = io::ListScanFiles(dir.string());
  if (!files.ok()) return files.status();
  if (files->empty()) {
    return absl::InvalidArgumentError(absl::StrCat(dir.string(), ": no .pcd or .ply scan files"));
  }
  const std::string poses_path = (dir / kPosesFile).string();
  absl::StatusOr<std::vector<io::StampedPose>> poses = io::ReadTumFile(poses_path);
  if (!poses.ok()) return poses.status();
  if (poses->size() != files->size()) {
    return absl::InvalidArgumentError(absl::StrCat(
        dir.string(), " holds ", files->size(), " scan files but ", poses_path, " has ",
        poses->size(), " poses; they must match one to one, in file-name order"));
  }
  for (size_t i = 0; i < poses->size(); ++i) {
    if ((*poses)[i].stamp_ns < 0) {
      return absl::InvalidArgumentError(
          absl::StrCat(poses_path, ": pose ", i + 1, " has a negative time stamp"));
    }
  }
  const std::string extrinsic_path = (dir / kExtrinsicFile).string();
  if (extrinsic_required && access(extrinsic_path.c_str(), F_OK) != 0) {
    return absl::InvalidArgumentError(
        absl::StrCat(extrinsic_path,
                     " is missing: a planar laser's scans need its mounting base <- laser "
                     "(tx ty tz qx qy qz qw)"));
  }
  absl::StatusOr<core::Pose> extrinsic = io::ReadExtrinsicFile(extrinsic_path);
  if (!extrinsic.ok()) return extrinsic.status();
  run.files = *std::move(files);
  run.poses = *std::move(poses);
  run.extrinsic = *extrinsic;
  return run;
}

}  // namespace

absl::StatusOr<RunDirectory> ReadRunDirectory(const std::string& directory, bool ignore_laser) {
  absl::StatusOr<SensorRun> main = ReadSensorRun(directory, /*extrinsic_required=*/false);
  if (!main.ok()) return main.status();
  RunDirectory run;
  run.extrinsic = main->extrinsic;
  run.main_scans = main->files.size();
  const fs::path laser_dir = fs::path(directory) / kLaserSubdirectory;
  SensorRun laser;
  if (!ignore_laser && access((laser_dir / kPosesFile).c_str(), F_OK) == 0) {
    absl::StatusOr<SensorRun> read = ReadSensorRun(laser_dir, /*extrinsic_required=*/true);
    if (!read.ok()) {
      return absl::Status(read.status().code(),
                          absl::StrCat(read.status().message(),
                                       " (the planar laser's run; --no-laser ignores it)"));
    }
    laser = *std::move(read);
    run.laser_extrinsic = laser.extrinsic;
    run.laser_scans = laser.files.size();
  }
  // Merge by stamp, each sensor in its own order; a laser scan goes before a main scan of the
  // same stamp.
  run.entries.reserve(run.main_scans + run.laser_scans);
  size_t m = 0, l = 0;
  while (m < run.main_scans || l < run.laser_scans) {
    const bool take_laser =
        l < run.laser_scans &&
        (m >= run.main_scans || laser.poses[l].stamp_ns <= main->poses[m].stamp_ns);
    if (take_laser) {
      run.entries.push_back({laser.files[l], laser.poses[l], true});
      ++l;
    } else {
      run.entries.push_back({main->files[m], main->poses[m], false});
      ++m;
    }
  }
  return run;
}

absl::StatusOr<std::string> RunFingerprint(const RunDirectory& run) {
  if (run.entries.empty()) return absl::InvalidArgumentError("a run without scans");
  const RunEntry& first = run.entries.front();
  absl::StatusOr<std::string> read = core::ReadFile(first.file);
  if (!read.ok()) return read.status();
  std::string bytes = *std::move(read);
  const core::Pose& p = first.pose.pose;
  absl::StrAppendFormat(&bytes, "\n%d %.17g %.17g %.17g %.17g %.17g %.17g %.17g",
                        first.pose.stamp_ns, p.translation.x(), p.translation.y(),
                        p.translation.z(), p.rotation.x(), p.rotation.y(), p.rotation.z(),
                        p.rotation.w());
  unsigned char digest[SHA256_DIGEST_LENGTH];
  SHA256(reinterpret_cast<const unsigned char*>(bytes.data()), bytes.size(), digest);
  return absl::BytesToHexString(
      absl::string_view(reinterpret_cast<const char*>(digest), sizeof(digest)));
}

absl::StatusOr<client::Scan> RunDirectorySource::Get(size_t index) {
  const RunEntry& entry = run_.entries[index];
  absl::StatusOr<core::PointCloud> cloud = io::ReadScanFile(entry.file);
  if (!cloud.ok()) {
    failed_ = true;
    return cloud.status();
  }
  if (cloud->empty()) {
    failed_ = true;
    return absl::InvalidArgumentError(absl::StrCat(entry.file, ": no finite points"));
  }
  client::Scan scan;
  scan.stamp_ns = entry.pose.stamp_ns;
  scan.odom_pose = entry.pose.pose;
  scan.extrinsic = entry.planar_laser ? run_.laser_extrinsic : run_.extrinsic;
  if (entry.planar_laser) scan.sensor_kind = client::SensorKind::kLidar2dPlanar;
  scan.cloud = *std::move(cloud);
  const fs::path path(entry.file);
  scan.name = entry.planar_laser ? (fs::path(kLaserSubdirectory) / path.filename()).string()
                                 : path.filename().string();
  return scan;
}

}  // namespace hybridmap::cli
