// hybridmapd --store postgres://... as its own process, on a PostgreSQL server this test starts
// (storage/postgres/testing/): the same simulated LMS200 run uploaded through SQLite and through
// PostgreSQL registers alike and answers the same tiles, byte for byte. Skipped, saying why, only
// where PostgreSQL cannot start.
#include <gtest/gtest.h>

#include <chrono>
#include <cstdio>
#include <memory>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "storage/postgres/testing/postgres_server.h"
#include "tests/testing/server_process.h"

namespace hybridmap {
namespace {

using testing::RunCommand;
using testing::ServerProcess;
using testing::TempDir;

constexpr int kStops = 6;

struct Answers {
  nlohmann::json info;
  std::string trajectory;
  std::string points_tiles;  // `hybridmap tiles --json`, LOD 0 and 1
};

std::string Cli(const std::vector<std::string>& args) {
  std::vector<std::string> argv = {HYBRIDMAP_CLI_PATH};
  argv.insert(argv.end(), args.begin(), args.end());
  std::string out;
  EXPECT_EQ(RunCommand(argv, &out), 0) << out;
  return out;
}

// Creates map "lab" on `server`, uploads `run` waiting for registration, and reads back.
Answers UploadAndRead(const ServerProcess& server, const std::string& run) {
  const std::string at = server.address();
  Cli({"map", "create", "--server", at, "lab"});
  Cli({"upload", "--server", at, "--map", "lab", "--robot", "r1", "--sensor", "lms200",
       "--wait-registered", run});
  Answers answers;
  answers.info = nlohmann::json::parse(Cli({"map", "info", "--server", at, "lab", "--json"}),
                                       nullptr, /*allow_exceptions=*/false);
  answers.trajectory = Cli({"map", "trajectory", "--server", at, "lab"});
  answers.points_tiles = Cli({"tiles", "--server", at, "lab", "--json", "--lod", "0"}) +
                         Cli({"tiles", "--server", at, "lab", "--json", "--lod", "1"});
  return answers;
}

TEST(PostgresE2ETest, AnLms200RunAnswersAsOnSqlite) {
  const auto started = std::chrono::steady_clock::now();
  absl::StatusOr<std::unique_ptr<storage::testing::PostgresServer>> postgres =
      storage::testing::PostgresServer::Start();
  if (!postgres.ok()) GTEST_SKIP() << "PostgreSQL cannot start here: " << postgres.status();
  std::printf("[postgres] private server started in %.0f ms\n", (*postgres)->startup_ms());
  ASSERT_TRUE((*postgres)->CreateDatabase("e2e").ok());
  TempDir dir;
  const std::string run = dir.File("run");
  Cli({"simulate", "--scene", HYBRIDMAP_SOURCE_DIR "/sim/scenes/lab.json", "--sensor", "lms200",
       "--stops", std::to_string(kStops), "--seed", "5", "--out", run});

  ServerProcess sqlite(HYBRIDMAPD_PATH, dir.File("map.sqlite"), dir.path());
  // One version per scan and no hybrid pass: the map does not depend on when scans arrive.
  const std::vector<std::string> reproducible = {"--hybrid-pass", "off", "--max-batch-scans", "1"};
  ASSERT_TRUE(sqlite.Start(0, reproducible));
  const Answers on_sqlite = UploadAndRead(sqlite, run);
  EXPECT_EQ(sqlite.Terminate(), 0);

  const std::string uri = (*postgres)->Uri("e2e");
  ServerProcess pg(HYBRIDMAPD_PATH, uri, dir.path());
  ASSERT_TRUE(pg.Start(0, reproducible));
  const Answers on_postgres = UploadAndRead(pg, run);

  ASSERT_EQ(on_postgres.info.value("scans", 0), kStops) << on_postgres.info.dump();
  EXPECT_EQ(on_postgres.info.value("pending", -1), 0);
  EXPECT_EQ(on_postgres.info.value("registered", -1), on_sqlite.info.value("registered", -2));
  EXPECT_EQ(on_postgres.info.value("version", -1), on_sqlite.info.value("version", -2));
  EXPECT_EQ(on_postgres.trajectory, on_sqlite.trajectory);
  EXPECT_FALSE(on_postgres.points_tiles.empty());
  EXPECT_EQ(on_postgres.points_tiles, on_sqlite.points_tiles) << "tile listings differ";

  // A second hybridmapd on the same database is refused (one writer process per database).
  std::string out;
  EXPECT_EQ(RunCommand({HYBRIDMAPD_PATH, "--listen", "127.0.0.1:0", "--store", uri}, &out), 3);
  // --store and --db together are a usage error.
  EXPECT_EQ(RunCommand({HYBRIDMAPD_PATH, "--store", uri, "--db", dir.File("x.sqlite")}, &out), 2);

  // What was stored survives a restart of the server.
  EXPECT_EQ(pg.Terminate(), 0);
  ASSERT_TRUE(pg.Start(0, reproducible));
  EXPECT_EQ(Cli({"tiles", "--server", pg.address(), "lab", "--json", "--lod", "0"}) +
                Cli({"tiles", "--server", pg.address(), "lab", "--json", "--lod", "1"}),
            on_sqlite.points_tiles);
  EXPECT_EQ(pg.Terminate(), 0);
  std::printf("[postgres] e2e took %.1f s\n",
              std::chrono::duration<double>(std::chrono::steady_clock::now() - started).count());
}

}  // namespace
}  // namespace hybridmap
