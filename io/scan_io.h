// Reading and writing the files a recorded run consists of: scans as PCD or PLY, poses in TUM
// format, the sensor extrinsic. PCD/PLY parsing is PCL's (pcl_io), kept out of this header.
#ifndef HYBRIDMAP_IO_SCAN_IO_H_
#define HYBRIDMAP_IO_SCAN_IO_H_

#include <cstdint>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/point_cloud.h"
#include "core/pose.h"

namespace hybridmap::io {

// Reads a .pcd or .ply scan (by extension, case-insensitive): fields x y z, plus intensity when
// the file has an `intensity` field. Points with a non-finite coordinate are dropped (organised
// clouds mark missing returns that way). NOT_FOUND when absent, INVALID_ARGUMENT when unreadable.
absl::StatusOr<core::PointCloud> ReadScanFile(const std::string& path);

// Writes a .pcd (binary) or .ply (binary little endian) scan, with intensity when present.
absl::Status WriteScanFile(const std::string& path, const core::PointCloud& cloud);

// One line of a TUM trajectory file: `t tx ty tz qx qy qz qw`.
struct StampedPose {
  int64_t stamp_ns = 0;  // t in seconds, kept as integer nanoseconds
  core::Pose pose;
};

// Reads a TUM trajectory: one pose per line, `#` comments and blank lines skipped. Every line is
// validated (finite, unit quaternion); the error names the file and line.
absl::StatusOr<std::vector<StampedPose>> ReadTumFile(const std::string& path);
// Writes `t tx ty tz qx qy qz qw` with nanosecond-exact time stamps (t printed with 9 decimals).
absl::Status WriteTumFile(const std::string& path, const std::vector<StampedPose>& poses);
// The poses of `stamped`, without their time stamps.
std::vector<core::Pose> PosesOf(const std::vector<StampedPose>& stamped);
std::string FormatTumLine(const StampedPose& pose);

// Reads `tx ty tz qx qy qz qw` (one line, `base ← sensor`). Identity when the file is absent.
absl::StatusOr<core::Pose> ReadExtrinsicFile(const std::string& path);
absl::Status WriteExtrinsicFile(const std::string& path, const core::Pose& extrinsic);

// Scan files of a run directory (.pcd/.ply), sorted by file name.
absl::StatusOr<std::vector<std::string>> ListScanFiles(const std::string& directory);

}  // namespace hybridmap::io

#endif  // HYBRIDMAP_IO_SCAN_IO_H_
