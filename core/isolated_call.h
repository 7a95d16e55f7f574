// Runs code that may crash on its input in a child process, with a time and a memory bound, so
// that the caller survives whatever the input makes it do.
//
// Found by the fuzz targets (docs/reliability.md, "Fuzzing"): Draco's decoder asks for 13.5 GB
// for a 64-byte payload, PCL's PCD and PLY readers segfault or fail an assert() on malformed
// files. The server's scan intake (core::DecodeDracoIsolated) and io::ReadScanFile run them here.
#ifndef HYBRIDMAP_CORE_ISOLATED_CALL_H_
#define HYBRIDMAP_CORE_ISOLATED_CALL_H_

#include <cstddef>
#include <functional>
#include <string>

#include "absl/status/statusor.h"

namespace hybridmap::core {

inline constexpr int kDefaultIsolatedCallTimeoutMs = 60'000;

struct IsolatedCallLimits {
  // The child is killed after this long.
  int timeout_ms = kDefaultIsolatedCallTimeoutMs;
  // Address space the child may map beyond what it inherits (RLIMIT_AS); 0: no limit. Not
  // applied in sanitizer builds (ASan's and TSan's shadow mappings do not fit under a limit).
  size_t memory_budget_bytes = 0;
};

// Forks; the child resets every signal to its default action (it never runs the parent's
// handlers), runs `work` and sends the bytes it returns back through a pipe, then exits with
// _exit (no destructors, no atexit handlers, no leak check). Returns those bytes.
// INTERNAL when the child crashed (naming the signal), ran out of its memory budget
// (std::bad_alloc: "out of memory") or exited without answering; DEADLINE_EXCEEDED when it ran
// past the timeout (it is killed then); UNAVAILABLE when no child could be made. Blocks until
// the child has ended; reentrant.
//
// `work` runs in a copy of a possibly multi-threaded process where only this thread exists: it
// must not wait for other threads or for locks they may hold (decoders that only allocate and
// compute, readers of one file); an exception it throws ends the child with an error.
absl::StatusOr<std::string> RunIsolated(const std::function<std::string()>& work,
                                        const IsolatedCallLimits& limits = {});

}  // namespace hybridmap::core

#endif  // HYBRIDMAP_CORE_ISOLATED_CALL_H_
