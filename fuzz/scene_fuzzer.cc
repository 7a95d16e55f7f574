// A simulator scene (sim::ParseScene: the JSON of sim/scenes/*.json), with no models directory,
// so that furniture references are checked but no model is loaded.
#include <cstddef>
#include <cstdint>
#include <string>

#include "sim/scene.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);
  (void)hybridmap::sim::ParseScene(text, "/nonexistent-hybridmap-fuzz", "fuzz scene");
  return 0;
}
