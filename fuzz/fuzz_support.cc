#include "fuzz/fuzz_support.h"

#include <unistd.h>

#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>

namespace hybridmap::fuzz {
namespace {

// Removes the scratch file when the process exits normally (libFuzzer's -runs/-max_total_time).
struct ScratchFile {
  std::string path;
  ~ScratchFile() {
    if (!path.empty()) std::remove(path.c_str());
  }
};

}  // namespace

std::string WriteScratchFile(const uint8_t* data, size_t size, const std::string& extension) {
  const std::string path = (std::filesystem::temp_directory_path() /
                            ("hybridmap-fuzz-" + std::to_string(getpid()) + extension))
                               .string();
  static ScratchFile scratch;
  scratch.path = path;
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  out.write(reinterpret_cast<const char*>(data), static_cast<std::streamsize>(size));
  out.close();
  if (!out) {
    std::fprintf(stderr, "fuzz harness: cannot write %s\n", path.c_str());
    std::abort();
  }
  return path;
}

}  // namespace hybridmap::fuzz
