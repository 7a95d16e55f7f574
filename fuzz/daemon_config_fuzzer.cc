// hybridmapd's YAML config (--config; service::LoadDaemonConfig, then the range checks that run
// once every source is merged).
#include <cstddef>
#include <cstdint>
#include <string>

#include "fuzz/fuzz_support.h"
#include "service/daemon_options.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string path = hybridmap::fuzz::WriteScratchFile(data, size, ".yaml");
  auto options = hybridmap::service::LoadDaemonConfig(path, hybridmap::service::DaemonOptions{});
  if (options.ok()) (void)hybridmap::service::ValidateDaemonOptions(*options);
  return 0;
}
