// Start-up refusals of the real hybridmapd: a second server on a database one already serves, a
// port one already listens on, a listen address gRPC would silently replace. Each must exit with
// the start-up code (3) and a message that says what to do, and leave the first server serving.
#include <gtest/gtest.h>

#include <string>

#include "tests/testing/server_process.h"

namespace hybridmap {
namespace {

using testing::RunCommand;
using testing::ServerProcess;
using testing::TempDir;

constexpr int kExitStartup = 3;
constexpr int kExitUsage = 2;

// hybridmapd with `args`, stdout and stderr together.
int RunDaemon(const std::string& args, std::string* output) {
  return RunCommand({"/bin/sh", "-c", std::string(HYBRIDMAPD_PATH) + " " + args + " 2>&1"}, output);
}

TEST(StartupE2ETest, ASecondServerOnTheSameDatabaseIsRefused) {
  TempDir dir;
  ServerProcess first(HYBRIDMAPD_PATH, dir.File("map.sqlite"), dir.path());
  ASSERT_TRUE(first.Start());

  std::string output;
  EXPECT_EQ(RunDaemon("--listen 127.0.0.1:0 --db " + dir.File("map.sqlite"), &output), kExitStartup)
      << output;
  EXPECT_NE(
      output.find("is in use by another hybridmapd (pid " + std::to_string(first.pid()) + ")"),
      std::string::npos)
      << output;
  EXPECT_TRUE(first.running());
  EXPECT_EQ(first.Terminate(), 0);

  // Once the first has stopped, the database is free again.
  ServerProcess again(HYBRIDMAPD_PATH, dir.File("map.sqlite"), dir.path());
  ASSERT_TRUE(again.Start());
  EXPECT_EQ(again.Terminate(), 0);
}

TEST(StartupE2ETest, APortInUseAndAPortOutOfRangeAreRefused) {
  TempDir dir;
  ServerProcess first(HYBRIDMAPD_PATH, dir.File("a.sqlite"), dir.path());
  ASSERT_TRUE(first.Start());

  std::string output;
  EXPECT_EQ(RunDaemon("--listen " + first.address() + " --db " + dir.File("b.sqlite"), &output),
            kExitStartup)
      << output;
  EXPECT_NE(output.find("cannot listen on " + first.address()), std::string::npos) << output;

  EXPECT_EQ(RunDaemon("--listen 127.0.0.1:99999 --db " + dir.File("c.sqlite"), &output), kExitUsage)
      << output;
  EXPECT_NE(output.find("port \"99999\" is not a number in 0..65535"), std::string::npos) << output;
  EXPECT_TRUE(first.running());
  EXPECT_EQ(first.Terminate(), 0);
}

}  // namespace
}  // namespace hybridmap
