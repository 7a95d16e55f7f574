// MapStore::BackupTo: a copy that opens as a database with the same content, taken while the
// writer goes on writing.
#include <gtest/gtest.h>

#include <atomic>
#include <thread>

#include "storage/sqlite/sqlite_map_store.h"
#include "storage/testing/test_util.h"

namespace hybridmap::storage {
namespace {

TEST(BackupTest, TheCopyOpensWithTheSameMapsWhileTheWriterGoesOn) {
  testing::TempDir dir;
  SqliteOptions options;
  options.path = dir.File("map.db");
  options.synchronous_full = false;
  auto store = SqliteMapStore::Open(options);
  ASSERT_TRUE(store.ok()) << store.status();
  ASSERT_TRUE((*store)->CreateMap("lab", "the lab").ok());
  // Another connection keeps writing during the backup.
  auto writer = SqliteMapStore::Open(options);
  ASSERT_TRUE(writer.ok());
  std::atomic<bool> stop{false};
  std::atomic<int> written{0};
  std::thread busy([&] {
    for (int i = 0; !stop.load(); ++i) {
      if ((*writer)->CreateMap("m" + std::to_string(i), "").ok()) ++written;
    }
  });
  while (written.load() < 5) std::this_thread::yield();
  const absl::Status backed_up = (*store)->BackupTo(dir.File("copy.db"));
  const int after_backup = written.load();
  while (written.load() < after_backup + 5) std::this_thread::yield();
  stop = true;
  busy.join();
  ASSERT_TRUE(backed_up.ok()) << backed_up;

  SqliteOptions copy_options;
  copy_options.path = dir.File("copy.db");
  auto copy = SqliteMapStore::Open(copy_options);
  ASSERT_TRUE(copy.ok()) << copy.status();
  EXPECT_EQ(*(*copy)->IntegrityCheck(), "ok");
  auto lab = (*copy)->GetMap("lab");
  ASSERT_TRUE(lab.ok());
  EXPECT_EQ(lab->description, "the lab");
  auto maps = (*copy)->ListMaps();
  auto now = (*store)->ListMaps();
  ASSERT_TRUE(maps.ok() && now.ok());
  // A snapshot: some of the writer's maps, not those made after the backup returned.
  EXPECT_GE(maps->size(), 1u + 5);
  EXPECT_LT(maps->size(), now->size());

  EXPECT_EQ((*store)->BackupTo(dir.File("copy.db")).code(), absl::StatusCode::kAlreadyExists);
  EXPECT_FALSE((*store)->BackupTo(dir.File("no/such/dir/copy.db")).ok());
}

}  // namespace
}  // namespace hybridmap::storage
