// What the fuzz targets share: the readers that take a path get the input through a file.
#ifndef HYBRIDMAP_FUZZ_FUZZ_SUPPORT_H_
#define HYBRIDMAP_FUZZ_FUZZ_SUPPORT_H_

#include <cstddef>
#include <cstdint>
#include <string>

namespace hybridmap::fuzz {

// Writes `data` to this process's scratch file `<tmp>/hybridmap-fuzz-<pid><extension>` (the same
// file for every input of the process, replaced each time) and returns its path. Aborts when the
// file cannot be written: that is the harness failing, not the code under test.
std::string WriteScratchFile(const uint8_t* data, size_t size, const std::string& extension);

}  // namespace hybridmap::fuzz

#endif  // HYBRIDMAP_FUZZ_FUZZ_SUPPORT_H_
