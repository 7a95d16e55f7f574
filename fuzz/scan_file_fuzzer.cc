// A scan file of a recorded run (io::ReadScanFile: PCL's PCD or PLY reader, then the field
// checks), as `hybridmap upload` reads it. Built twice: HYBRIDMAP_FUZZ_SCAN_EXTENSION is ".pcd"
// (fuzz_pcd_scan) or ".ply" (fuzz_ply_scan).
#include <cmath>
#include <cstddef>
#include <cstdint>

#include "fuzz/fuzz_support.h"
#include "io/scan_io.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string path =
      hybridmap::fuzz::WriteScratchFile(data, size, HYBRIDMAP_FUZZ_SCAN_EXTENSION);
  auto cloud = hybridmap::io::ReadScanFile(path);
  if (!cloud.ok()) return 0;
  // "Points with a non-finite coordinate are dropped" (scan_io.h).
  for (const auto& p : cloud->points) {
    if (!p.allFinite()) __builtin_trap();
  }
  return 0;
}
