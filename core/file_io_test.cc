#include "core/file_io.h"

#include <gtest/gtest.h>
#include <unistd.h>

#include <cstdio>
#include <filesystem>
#include <string>

namespace hybridmap::core {
namespace {

std::string TempPath(const std::string& name) {
  return (std::filesystem::temp_directory_path() /
          ("hm_file_io_" + std::to_string(getpid()) + "_" + name))
      .string();
}

TEST(FileIoTest, BinaryBytesRoundTrip) {
  const std::string path = TempPath("bytes");
  std::string bytes = "ply\n";
  for (int i = 0; i < 70'000; ++i) bytes.push_back(static_cast<char>(i % 256));  // NULs included
  ASSERT_TRUE(WriteFile(path, bytes).ok());
  absl::StatusOr<std::string> back = ReadFile(path);
  ASSERT_TRUE(back.ok()) << back.status();
  EXPECT_EQ(*back, bytes);
  // A second write replaces the contents, it does not append.
  ASSERT_TRUE(WriteFile(path, "x").ok());
  EXPECT_EQ(*ReadFile(path), "x");
  std::remove(path.c_str());
}

TEST(FileIoTest, MissingAndUnwritableFilesAreNamed) {
  const std::string missing = TempPath("missing");
  const absl::StatusOr<std::string> read = ReadFile(missing);
  EXPECT_EQ(read.status().code(), absl::StatusCode::kNotFound);
  EXPECT_NE(read.status().message().find(missing), std::string::npos) << read.status();
  const std::string unwritable = TempPath("no_such_dir") + "/file";
  const absl::Status write = WriteFile(unwritable, "x");
  EXPECT_EQ(write.code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_NE(write.message().find(unwritable), std::string::npos) << write;
}

}  // namespace
}  // namespace hybridmap::core
