#include "storage/sqlite/process_lock.h"

#include <gtest/gtest.h>
#include <unistd.h>

#include <fstream>
#include <string>

#include "storage/testing/test_util.h"

namespace hybridmap::storage {
namespace {

TEST(ProcessLockTest, OneHolderAtATimeAndTheSecondIsToldWho) {
  testing::TempDir dir;
  const std::string db = dir.File("map.sqlite");
  auto first = ProcessLock::Acquire(db);
  ASSERT_TRUE(first.ok()) << first.status();
  EXPECT_EQ((*first)->path(), db + ".lock");
  std::ifstream pid_file(db + ".lock");
  std::string pid;
  pid_file >> pid;
  EXPECT_EQ(pid, std::to_string(getpid()));

  // flock locks belong to the open file: a second Acquire conflicts even in this process.
  auto second = ProcessLock::Acquire(db);
  ASSERT_FALSE(second.ok());
  EXPECT_EQ(second.status().code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_NE(second.status().message().find("in use by another hybridmapd (pid " + pid + ")"),
            absl::string_view::npos)
      << second.status().message();

  first->reset();  // released: the next one gets it
  EXPECT_TRUE(ProcessLock::Acquire(db).ok());
  EXPECT_TRUE(ProcessLock::Acquire(":memory:").ok());
}

TEST(ProcessLockTest, AnUncreatableLockFileIsUnavailable) {
  auto lock = ProcessLock::Acquire("/nonexistent-dir/map.sqlite");
  ASSERT_FALSE(lock.ok());
  EXPECT_EQ(lock.status().code(), absl::StatusCode::kUnavailable);
  EXPECT_NE(lock.status().message().find("/nonexistent-dir/map.sqlite.lock"),
            absl::string_view::npos);
}

}  // namespace
}  // namespace hybridmap::storage
