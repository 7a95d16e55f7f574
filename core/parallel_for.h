// A blocking parallel loop over an index range for the pipeline's data-parallel passes (the
// submap's k-nearest normals): the range is cut into one contiguous chunk per thread, the calling
// thread runs the first chunk itself, and the call returns when every chunk is done. No pool: a
// thread start costs tens of microseconds, against passes of tens of milliseconds.
#ifndef HYBRIDMAP_CORE_PARALLEL_FOR_H_
#define HYBRIDMAP_CORE_PARALLEL_FOR_H_

#include <algorithm>
#include <cstddef>
#include <system_error>
#include <thread>
#include <vector>

namespace hybridmap::core {

// Calls `body(begin, end, chunk)` for `threads` (at least 1, at most `count`) contiguous chunks
// [begin, end) covering [0, count), chunk 0 first, on the calling thread. `body` must only write
// what its own indices own; results then do not depend on the thread count. Ranges shorter than
// `min_per_thread` per thread use fewer threads. A chunk whose thread cannot be started (the
// process is out of threads) runs on the calling thread: never an exception.
template <class Body>
void ParallelFor(size_t count, int threads, size_t min_per_thread, const Body& body) {
  if (count == 0) return;
  const size_t by_size = std::max<size_t>(1, count / std::max<size_t>(1, min_per_thread));
  const size_t n = std::min({static_cast<size_t>(std::max(threads, 1)), count, by_size});
  const size_t chunk = (count + n - 1) / n;
  std::vector<std::thread> workers;
  workers.reserve(n - 1);
  std::vector<size_t> inline_chunks;  // chunks no thread could be started for
  for (size_t t = 1; t < n; ++t) {
    const size_t begin = t * chunk;
    const size_t end = std::min(count, begin + chunk);
    if (begin >= end) break;
    try {
      workers.emplace_back([&body, begin, end, t] { body(begin, end, t); });
    } catch (const std::system_error&) {  // out of threads (EAGAIN): run it here instead
      inline_chunks.push_back(t);
    }
  }
  body(0, std::min(count, chunk), size_t{0});
  for (const size_t t : inline_chunks) body(t * chunk, std::min(count, t * chunk + chunk), t);
  for (std::thread& w : workers) w.join();
}

}  // namespace hybridmap::core

#endif  // HYBRIDMAP_CORE_PARALLEL_FOR_H_
