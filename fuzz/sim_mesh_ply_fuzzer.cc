// A library model's mesh as the simulator and the model library read it (sim::ReadPlyMesh).
#include <cstddef>
#include <cstdint>

#include "fuzz/fuzz_support.h"
#include "sim/mesh.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string path = hybridmap::fuzz::WriteScratchFile(data, size, ".ply");
  auto mesh = hybridmap::sim::ReadPlyMesh(path);
  if (!mesh.ok()) return 0;
  const int n = static_cast<int>(mesh->vertices.size());
  for (const auto& t : mesh->triangles) {
    if (t.minCoeff() < 0 || t.maxCoeff() >= n) __builtin_trap();
  }
  return 0;
}
