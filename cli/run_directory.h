// A recorded run directory as `hybridmap upload DIR` reads it, and the scan source that uploads
// it: one .pcd/.ply per scan (file-name order), poses.txt (TUM, one odometry pose map ← base per
// scan, in the same order) and extrinsic.txt (base ← sensor; identity when absent).
//
// A planar laser beside the main sensor (`hybridmap-sim simulate --planar-laser` writes one):
// when DIR/laser/poses.txt exists, DIR/laser/ is a second run of the same layout whose
// extrinsic.txt (base ← laser) is required. Its scans are uploaded in the same session,
// interleaved with the main sensor's by time stamp (each sensor's own order is kept; at equal
// stamps the laser scan comes first, since its pose anchors the frame taken at the same time),
// with sensor kind kLidar2dPlanar and the laser's extrinsic. The main scans carry no kind of
// their own (UploadOptions::sensor_kind, i.e. --sensor, applies).
#ifndef HYBRIDMAP_CLI_RUN_DIRECTORY_H_
#define HYBRIDMAP_CLI_RUN_DIRECTORY_H_

#include <cstddef>
#include <optional>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "client/scan_uploader.h"
#include "core/pose.h"
#include "io/scan_io.h"

namespace hybridmap::cli {

inline constexpr char kLaserSubdirectory[] = "laser";

// One scan to upload: its file, odometry pose and which sensor took it.
struct RunEntry {
  std::string file;
  io::StampedPose pose;
  bool planar_laser = false;
};

struct RunDirectory {
  std::vector<RunEntry> entries;  // upload order
  core::Pose extrinsic;           // base ← main sensor
  core::Pose laser_extrinsic;     // base ← planar laser (with laser scans)
  size_t main_scans = 0;
  size_t laser_scans = 0;  // 0: no laser directory (or it was ignored)
};

// Reads and checks `directory` (and its laser/ subdirectory unless `ignore_laser`): every file
// list and pose file is checked here, before anything is sent. INVALID_ARGUMENT (or the reader's
// status) naming the file at fault: no scan files, scans and poses not one to one, a negative
// stamp, a laser directory without extrinsic.txt.
absl::StatusOr<RunDirectory> ReadRunDirectory(const std::string& directory, bool ignore_laser);

// What the recording is, so that a new run recorded into a directory of the same name is not
// taken for the old one's resumption: the SHA-256 (64 lower-case hex digits) of the first scan
// file's bytes (in upload order), its time stamp and its odometry pose. The reader's error when
// the file cannot be read.
absl::StatusOr<std::string> RunFingerprint(const RunDirectory& run);

// Scans of a RunDirectory, read one file at a time when the uploader asks for it.
class RunDirectorySource : public client::ScanSource {
 public:
  explicit RunDirectorySource(RunDirectory run) : run_(std::move(run)) {}

  size_t size() const override { return run_.entries.size(); }
  absl::StatusOr<client::Scan> Get(size_t index) override;

  // True when a scan file could not be read (the user's data, not the network, is at fault).
  bool failed() const { return failed_; }

 private:
  const RunDirectory run_;
  bool failed_ = false;
};

}  // namespace hybridmap::cli

#endif  // HYBRIDMAP_CLI_RUN_DIRECTORY_H_
