// Start-up refusals of the real hybridmapd: a second server on a database one already serves, a
// port one already listens on, a listen address gRPC would silently replace, a database it cannot
// write, a database with a damaged page. Each must exit with the start-up code (3) and a message
// that says what to do, and leave the first server serving. And `hybridmap admin check`, the
// full check of a database being served.
#include <gtest/gtest.h>
#include <sqlite3.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cstdio>
#include <fstream>
#include <string>
#include <vector>

#include "tests/testing/server_process.h"

namespace hybridmap {
namespace {

using testing::RunCommand;
using testing::ServerProcess;
using testing::TempDir;

constexpr int kExitStartup = 3;
constexpr int kExitUsage = 2;

// hybridmapd with `args`, stdout and stderr together; one that serves instead of exiting is
// stopped after 20 s (exit 124).
int RunDaemon(const std::string& args, std::string* output) {
  return RunCommand(
      {"/bin/sh", "-c", "timeout 20 " + std::string(HYBRIDMAPD_PATH) + " " + args + " 2>&1"},
      output);
}

int RunCli(const std::string& args, std::string* output) {
  return RunCommand({"/bin/sh", "-c", std::string(HYBRIDMAP_CLI_PATH) + " " + args + " 2>&1"},
                    output);
}

// Runs `sql` on the SQLite file `db` (the server stopped), foreign keys not enforced.
void ExecSql(const std::string& db, const std::string& sql) {
  sqlite3* con = nullptr;
  ASSERT_EQ(sqlite3_open(db.c_str(), &con), SQLITE_OK);
  char* error = nullptr;
  EXPECT_EQ(sqlite3_exec(con, sql.c_str(), nullptr, nullptr, &error), SQLITE_OK)
      << (error != nullptr ? error : "");
  sqlite3_free(error);
  sqlite3_close(con);
}

int64_t QueryInt(const std::string& db, const std::string& sql) {
  sqlite3* con = nullptr;
  EXPECT_EQ(sqlite3_open_v2(db.c_str(), &con, SQLITE_OPEN_READONLY, nullptr), SQLITE_OK);
  sqlite3_stmt* st = nullptr;
  EXPECT_EQ(sqlite3_prepare_v2(con, sql.c_str(), -1, &st, nullptr), SQLITE_OK);
  int64_t value = -1;
  if (sqlite3_step(st) == SQLITE_ROW) value = sqlite3_column_int64(st, 0);
  sqlite3_finalize(st);
  sqlite3_close(con);
  return value;
}

// A database with a map, made by a server that then stopped (its WAL folded into the file).
void MakeDatabase(const TempDir& dir, const std::string& db) {
  ServerProcess server(HYBRIDMAPD_PATH, db, dir.path());
  ASSERT_TRUE(server.Start());
  std::string out;
  ASSERT_EQ(RunCli("map create --server " + server.address() + " lab", &out), 0) << out;
  ASSERT_EQ(server.Terminate(), 0);
  ExecSql(db, "PRAGMA wal_checkpoint(TRUNCATE)");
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

// The file's immutable attribute (chattr +i) is set while this lives, when the file system and
// the privileges allow it; else (not root) its write permission is taken away.
class ReadOnlyFile {
 public:
  explicit ReadOnlyFile(std::string path) : path_(std::move(path)) {
    std::string out;
    immutable_ = RunCommand({"/bin/sh", "-c", "chattr +i '" + path_ + "' 2>&1"}, &out) == 0;
    if (!immutable_ && geteuid() != 0) chmod(path_.c_str(), 0444);
  }
  ~ReadOnlyFile() {
    std::string out;
    if (immutable_) RunCommand({"/bin/sh", "-c", "chattr -i '" + path_ + "' 2>&1"}, &out);
    chmod(path_.c_str(), 0644);
  }
  // False: root without the immutable attribute, which writes any file.
  bool effective() const { return immutable_ || geteuid() != 0; }

 private:
  std::string path_;
  bool immutable_ = false;
};

TEST(StartupE2ETest, ADatabaseThatCannotBeWrittenIsRefusedAtStartUp) {
  TempDir dir;
  const std::string db = dir.File("map.sqlite");
  MakeDatabase(dir, db);
  ReadOnlyFile read_only(db);
  if (!read_only.effective()) GTEST_SKIP() << "chattr +i is not possible here (root)";
  std::string output;
  EXPECT_EQ(RunDaemon("--listen 127.0.0.1:0 --db " + db, &output), kExitStartup) << output;
  EXPECT_NE(output.find("cannot open database sqlite:" + db + ": database '" + db +
                        "' can only be read (its file permissions, an immutable attribute "
                        "(lsattr) or a read-only mount): the writer needs to write it; make it "
                        "writable, or serve a copy"),
            std::string::npos)
      << output;
}

TEST(StartupE2ETest, ADatabaseWithADamagedPageIsRefusedSayingWhatIsWrong) {
  TempDir dir;
  const std::string db = dir.File("map.sqlite");
  MakeDatabase(dir, db);
  // Overwrite the root page of the audit trail (a leaf here; nothing reads it at start-up, so a
  // server that does not check serves the file) with garbage.
  const int64_t page_size = QueryInt(db, "PRAGMA page_size");
  const int64_t root = QueryInt(db, "SELECT rootpage FROM sqlite_schema WHERE name = 'audit_log'");
  ASSERT_GT(root, 1);
  {
    std::fstream file(db, std::ios::in | std::ios::out | std::ios::binary);
    file.seekp((root - 1) * page_size);
    const std::string garbage(static_cast<size_t>(page_size), '\xA5');
    file.write(garbage.data(), static_cast<std::streamsize>(garbage.size()));
    ASSERT_TRUE(file.good());
  }
  std::string output;
  EXPECT_EQ(RunDaemon("--listen 127.0.0.1:0 --db " + db, &output), kExitStartup) << output;
  EXPECT_NE(output.find("database sqlite:" + db +
                        " is damaged, not serving it; its quick check found 1 problems:\n  "
                        "executing in `PRAGMA quick_check`: database disk image is malformed"),
            std::string::npos)
      << output;
  EXPECT_NE(output.find("Restore it from a backup"), std::string::npos) << output;
}

TEST(StartupE2ETest, AdminCheckRunsTheFullCheckAndNamesWhatIsWrong) {
  TempDir dir;
  const std::string db = dir.File("map.sqlite");
  ServerProcess server(HYBRIDMAPD_PATH, db, dir.path());
  ASSERT_TRUE(server.Start());
  std::string output;
  ASSERT_EQ(RunCli("admin check --server " + server.address(), &output), 0) << output;
  EXPECT_EQ(output.rfind("integrity: ok (", 0), 0u) << output;
  ASSERT_EQ(server.Terminate(), 0);
  // A session of a map that does not exist: the quick check at start-up does not look at
  // foreign keys, the full check does.
  ExecSql(db,
          "INSERT INTO robots(name, created_ns) VALUES ('r1', 0); "
          "INSERT INTO sessions(map_id, robot_id, name, created_ns) VALUES (999, 1, 's', 0)");
  ASSERT_TRUE(server.Start());
  EXPECT_EQ(RunCli("admin check --server " + server.address(), &output), 1) << output;
  EXPECT_NE(output.find("integrity: 1 problems ("), std::string::npos) << output;
  EXPECT_NE(output.find("  foreign key violation in table sessions rowid 1\n"), std::string::npos)
      << output;
  EXPECT_NE(output.find("error: the database is damaged: restore it from a backup"),
            std::string::npos)
      << output;
  EXPECT_EQ(server.Terminate(), 0);
}

}  // namespace
}  // namespace hybridmap
