// WriterActivity: whether the map writer (scan ingest and the registrations it queued) is busy,
// for the query lane (docs/query.md, "Ingest before reads").
//
// The ingest handler calls Touch() for every upload message it reads and Begin()/End() around
// each registration job it queues; Busy() is true while a job is outstanding or for `quiet` after
// the last message. Lock-free (atomics), so the query lane can ask under its own lock.
//
// Thread safety: every method may be called from any thread.
#ifndef HYBRIDMAP_ENGINE_WRITER_ACTIVITY_H_
#define HYBRIDMAP_ENGINE_WRITER_ACTIVITY_H_

#include <atomic>
#include <chrono>
#include <cstdint>

namespace hybridmap::engine {

// How long after the last upload message the writer still counts as busy: longer than the gap
// between two scans of a robot streaming at 5 Hz or more, short enough that reads are back to full
// speed soon after the last robot stops.
inline constexpr std::chrono::milliseconds kDefaultWriterQuiet{250};

class WriterActivity {
 public:
  using Clock = std::chrono::steady_clock;

  explicit WriterActivity(std::chrono::milliseconds quiet = kDefaultWriterQuiet)
      : quiet_ns_(std::chrono::duration_cast<std::chrono::nanoseconds>(quiet).count()) {}

  // An upload message was read now.
  void Touch() { last_ns_.store(NowNs(), std::memory_order_relaxed); }
  // A registration job was queued / has finished (or was dropped).
  void Begin() { jobs_.fetch_add(1, std::memory_order_relaxed); }
  void End() { jobs_.fetch_sub(1, std::memory_order_relaxed); }

  bool Busy() const {
    if (jobs_.load(std::memory_order_relaxed) > 0) return true;
    const int64_t last = last_ns_.load(std::memory_order_relaxed);
    return last != kNever && NowNs() - last < quiet_ns_;
  }
  int64_t jobs() const { return jobs_.load(std::memory_order_relaxed); }

 private:
  static constexpr int64_t kNever = INT64_MIN;
  static int64_t NowNs() {
    return std::chrono::duration_cast<std::chrono::nanoseconds>(Clock::now().time_since_epoch())
        .count();
  }

  const int64_t quiet_ns_;
  std::atomic<int64_t> last_ns_{kNever};
  std::atomic<int64_t> jobs_{0};
};

}  // namespace hybridmap::engine

#endif  // HYBRIDMAP_ENGINE_WRITER_ACTIVITY_H_
