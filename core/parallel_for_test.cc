#include "core/parallel_for.h"

#include <gtest/gtest.h>

#include <atomic>
#include <set>
#include <thread>
#include <vector>

namespace hybridmap::core {
namespace {

// Every index is visited exactly once, by contiguous chunks numbered 0..n-1, chunk 0 on the
// calling thread, for counts that do and do not divide evenly.
TEST(ParallelForTest, CoversEveryIndexOnceInContiguousChunks) {
  for (const size_t count : {size_t{1}, size_t{7}, size_t{1000}, size_t{1001}}) {
    for (const int threads : {1, 2, 3, 8}) {
      std::vector<std::atomic<int>> visits(count);
      std::vector<std::atomic<int>> chunk_of(count);
      std::atomic<int> chunks{0};
      const std::thread::id caller = std::this_thread::get_id();
      std::atomic<bool> first_on_caller{false};
      ParallelFor(count, threads, 1, [&](size_t begin, size_t end, size_t chunk) {
        ++chunks;
        if (chunk == 0) first_on_caller = std::this_thread::get_id() == caller;
        for (size_t i = begin; i < end; ++i) {
          ++visits[i];
          chunk_of[i] = static_cast<int>(chunk);
        }
      });
      for (size_t i = 0; i < count; ++i) {
        ASSERT_EQ(visits[i], 1) << count << " " << threads << " " << i;
        if (i > 0) {
          ASSERT_GE(chunk_of[i], chunk_of[i - 1]);  // contiguous, in order
        }
      }
      EXPECT_EQ(chunks, std::min<int>(threads, static_cast<int>(count))) << count;
      EXPECT_TRUE(first_on_caller);
    }
  }
}

TEST(ParallelForTest, SmallRangesUseFewerThreadsAndEmptyRangesNone) {
  std::atomic<int> chunks{0};
  ParallelFor(100, 4, 60, [&](size_t, size_t, size_t) { ++chunks; });
  EXPECT_EQ(chunks, 1);  // 100 / 60 → one chunk
  chunks = 0;
  ParallelFor(250, 4, 60, [&](size_t, size_t, size_t) { ++chunks; });
  EXPECT_EQ(chunks, 4);  // 250 / 60 → 4
  chunks = 0;
  ParallelFor(0, 4, 1, [&](size_t, size_t, size_t) { ++chunks; });
  EXPECT_EQ(chunks, 0);
  ParallelFor(5, 0, 1, [&](size_t, size_t, size_t) { ++chunks; });
  EXPECT_EQ(chunks, 1);  // threads < 1 counts as 1
}

}  // namespace
}  // namespace hybridmap::core
