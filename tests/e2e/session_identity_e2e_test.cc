// What an upload session is (issue 22), through the real hybridmapd on 127.0.0.1 with a real
// SQLite file, the real CLI and client library and real Draco payloads:
//  - a new recording in a directory of the same name is refused (its fingerprint is not the
//    stored session's), never skipped as "already uploaded";
//  - no client can push a session's last seq ahead: a seq more than kMaxSeqAdvance past the last
//    stored one is INVALID_ARGUMENT, and a resume starts at the first seq the server lacks, so a
//    gap ends the upload with an error instead of skipping the scans the server never got;
//  - with authentication on, a session takes scans only from the token that opened it.
#include <grpcpp/create_channel.h>
#include <grpcpp/grpcpp.h>
#include <gtest/gtest.h>
#include <sqlite3.h>

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <random>
#include <string>
#include <vector>

#include "client/access_client.h"
#include "client/client.h"
#include "client/connection.h"
#include "client/scan_message.h"
#include "client/scan_uploader.h"
#include "core/draco_codec.h"
#include "hybridmap/v1/ingest.grpc.pb.h"
#include "io/scan_io.h"
#include "tests/testing/server_process.h"

namespace hybridmap {
namespace {

using grpc::StatusCode;
using testing::RunCommand;
using testing::ServerProcess;
using testing::TempDir;

constexpr char kMap[] = "lab";
constexpr char kAdminToken[] = "e2e-admin-token-0123456789abcdef";

core::PointCloud MakeCloud(uint32_t seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> d(-5.0f, 5.0f);
  core::PointCloud cloud;
  for (int i = 0; i < 3000; ++i) cloud.points.emplace_back(d(rng), d(rng), d(rng) * 0.2f + 1.0f);
  return cloud;
}

core::Pose MakeOdom(int index) {
  core::Pose p;
  p.translation = {0.3 * index, 0.0, 0.0};
  return p;
}

// Writes a run directory of `scans` scans drawn from `seed` (stamps 0, 1 s, ...: a simulator's
// run of the same length has the same stamps whatever its seed).
void WriteRun(const std::string& run, int scans, uint32_t seed) {
  std::filesystem::remove_all(run);
  std::filesystem::create_directories(run);
  std::vector<io::StampedPose> poses;
  for (int i = 0; i < scans; ++i) {
    char name[64];
    std::snprintf(name, sizeof(name), "/scan_%04d.pcd", i);
    ASSERT_TRUE(io::WriteScanFile(run + name, MakeCloud(seed * 1000 + i)).ok());
    poses.push_back({1'000'000'000LL * i, MakeOdom(i)});
  }
  ASSERT_TRUE(io::WriteTumFile(run + "/poses.txt", poses).ok());
}

// The answer of a `SELECT COUNT(*) ...` statement, straight from the SQLite file.
int64_t Count(const std::string& db, const std::string& sql) {
  sqlite3* con = nullptr;
  EXPECT_EQ(sqlite3_open_v2(db.c_str(), &con, SQLITE_OPEN_READONLY, nullptr), SQLITE_OK);
  sqlite3_stmt* st = nullptr;
  EXPECT_EQ(sqlite3_prepare_v2(con, sql.c_str(), -1, &st, nullptr), SQLITE_OK)
      << sqlite3_errmsg(con);
  int64_t n = -1;
  if (sqlite3_step(st) == SQLITE_ROW) n = sqlite3_column_int64(st, 0);
  sqlite3_finalize(st);
  sqlite3_close(con);
  return n;
}

int64_t SessionScans(const std::string& db, const std::string& session) {
  return Count(db,
               "SELECT COUNT(*) FROM scans s JOIN sessions e ON s.session_id = e.id WHERE "
               "e.name = '" +
                   session + "'");
}

// Runs `argv` with stderr joined to stdout (`output`); its exit status.
int RunWithStderr(const std::vector<std::string>& argv, std::string* output) {
  std::string command;
  for (const std::string& arg : argv) command += "'" + arg + "' ";
  return RunCommand({"/bin/sh", "-c", command + "2>&1"}, output);
}

class SessionIdentityTest : public ::testing::Test {
 protected:
  void SetUp() override {
    db_ = dir_.File("map.sqlite");
    server_ = std::make_unique<ServerProcess>(HYBRIDMAPD_PATH, db_, dir_.path());
  }
  void StartServer(const std::vector<std::string>& args = {"--hybrid-pass", "off"}) {
    ASSERT_TRUE(server_->Start(0, args));
  }
  std::vector<std::string> Upload(const std::string& run) const {
    return {HYBRIDMAP_CLI_PATH, "upload", "--server", server_->address(), "--map", kMap,
            "--robot",          "r1",     run};
  }

  TempDir dir_;
  std::string db_;
  std::unique_ptr<ServerProcess> server_;
};

TEST_F(SessionIdentityTest, ANewRunInADirectoryOfTheSameNameIsRefusedNeverSkipped) {
  StartServer();
  std::string out;
  ASSERT_EQ(
      RunCommand({HYBRIDMAP_CLI_PATH, "map", "create", "--server", server_->address(), kMap}, &out),
      0)
      << out;
  const std::string run = dir_.File("run");
  WriteRun(run, 6, 1);
  ASSERT_EQ(RunCommand(Upload(run), &out), 0) << out;
  ASSERT_EQ(SessionScans(db_, "r1.run"), 6);
  // The same recording again: a resume that has nothing left to send.
  ASSERT_EQ(RunCommand(Upload(run), &out), 0) << out;
  EXPECT_NE(out.find("done: 6/6 scans stored"), std::string::npos) << out;
  EXPECT_NE(out.find("resumed from seq 6 (6 skipped)"), std::string::npos) << out;

  // A new recording into run/: same file names, same stamps, other scans.
  WriteRun(run, 6, 2);
  ASSERT_EQ(RunWithStderr(Upload(run), &out), 1) << out;
  EXPECT_NE(out.find("error: session r1.run of map lab holds another recording (fingerprint "),
            std::string::npos)
      << out;
  EXPECT_NE(out.find("6 scans stored): nothing was uploaded. A new run recorded into a directory "
                     "of the same name needs a session of its own: upload it with --session NAME "
                     "(or rename the directory)"),
            std::string::npos)
      << out;
  EXPECT_NE(out.find("incomplete: 0/6 scans stored"), std::string::npos) << out;
  EXPECT_EQ(out.find("(6 skipped)"), std::string::npos) << out;
  EXPECT_EQ(SessionScans(db_, "r1.run"), 6);
  EXPECT_EQ(Count(db_, "SELECT COUNT(*) FROM scans"), 6);
  // What the message says to do works.
  std::vector<std::string> as_new = Upload(run);
  as_new.insert(as_new.end() - 1, {"--session", "r1.run-2"});
  ASSERT_EQ(RunCommand(as_new, &out), 0) << out;
  EXPECT_EQ(SessionScans(db_, "r1.run-2"), 6);
  EXPECT_EQ(server_->Terminate(), 0);
}

// One scan of (session, seq) on a raw stream as `token` ("": none); the stream's final status.
grpc::Status StreamScan(v1::Ingest::Stub* ingest, const std::string& token,
                        const std::string& session, uint64_t seq) {
  grpc::ClientContext context;
  if (!token.empty()) context.AddMetadata("authorization", "Bearer " + token);
  auto stream = ingest->StreamScans(&context);
  auto encoded = core::EncodeDraco(MakeCloud(77), {});
  EXPECT_TRUE(encoded.ok());
  client::ScanHeaderFields fields{kMap, "r1", session, seq, 5, {}, {}, v1::SENSOR_KIND_TOF_CAMERA};
  auto uploads = client::BuildScanUploads(fields, encoded.value_or(core::EncodedCloud{}));
  EXPECT_TRUE(uploads.ok());
  for (const v1::ScanUpload& m : uploads.value_or(std::vector<v1::ScanUpload>{})) {
    stream->Write(m);
  }
  stream->WritesDone();
  v1::ScanAck ack;
  while (stream->Read(&ack)) {
  }
  return stream->Finish();
}

class Scans : public client::ScanSource {
 public:
  explicit Scans(size_t n) : n_(n) {}
  size_t size() const override { return n_; }
  absl::StatusOr<client::Scan> Get(size_t index) override {
    client::Scan scan;
    scan.stamp_ns = static_cast<int64_t>(index) * 100'000'000;
    scan.odom_pose = MakeOdom(static_cast<int>(index));
    scan.cloud = MakeCloud(static_cast<uint32_t>(index));
    return scan;
  }

 private:
  size_t n_;
};

client::UploadResult UploadScans(client::Client& client, size_t n) {
  client::UploadOptions options;
  options.wait_for_registration = false;
  options.give_up_without_progress = std::chrono::milliseconds(5000);
  Scans source(n);
  return client::ScanUploader(client, {kMap, "r1", "r1.victim"}, options).Run(source);
}

TEST_F(SessionIdentityTest, ASeqJumpIsRefusedAndAResumeNeverSkipsWhatTheServerLacks) {
  StartServer();
  client::Client client(client::CreateChannel(server_->address()));
  ASSERT_TRUE(client.CreateMap(kMap, "").ok());
  const client::UploadResult first = UploadScans(client, 10);
  ASSERT_TRUE(first.status.ok()) << first.status;
  auto channel = grpc::CreateChannel(server_->address(), grpc::InsecureChannelCredentials());
  auto ingest = v1::Ingest::NewStub(channel);

  // Seq 1000 into a session that holds 1..10: beyond the window.
  const grpc::Status jump = StreamScan(ingest.get(), "", "r1.victim", 1000);
  EXPECT_EQ(jump.error_code(), StatusCode::INVALID_ARGUMENT) << jump.error_message();
  EXPECT_EQ(jump.error_message(),
            "scan seq 1000 of session \"r1.victim\": seq 1000 of session 'r1.victim' is more than "
            "64 past its last stored seq 10 (the window a session may advance by); send seq 11 "
            "next");
  // Nor can a new session start far out.
  EXPECT_EQ(StreamScan(ingest.get(), "", "r1.fresh", 65).error_code(),
            StatusCode::INVALID_ARGUMENT);
  EXPECT_TRUE(StreamScan(ingest.get(), "", "r1.fresh", 64).ok());
  EXPECT_EQ(SessionScans(db_, "r1.victim"), 10);

  // Within the window a stray seq 40 leaves a gap: the session state says where it starts.
  ASSERT_TRUE(StreamScan(ingest.get(), "", "r1.victim", 40).ok());
  absl::StatusOr<client::SessionState> state = client.GetSessionState(kMap, "r1.victim");
  ASSERT_TRUE(state.ok()) << state.status();
  EXPECT_EQ(state->last_seq, 40u);
  EXPECT_EQ(state->scan_count, 11u);
  EXPECT_EQ(state->first_missing_seq, 11u);
  // The victim's next upload resumes at 11, not after 40: the server refuses to fill the gap and
  // the upload fails, saying so; scans 11..20 are not reported stored.
  const client::UploadResult second = UploadScans(client, 20);
  EXPECT_EQ(second.status.code(), absl::StatusCode::kFailedPrecondition) << second.status;
  EXPECT_NE(second.status.message().find("seq 11 of session 'r1.victim' is below its last stored "
                                         "seq 40 and was never stored"),
            std::string::npos)
      << second.status;
  EXPECT_EQ(second.summary.resumed_from_seq, 10u);
  EXPECT_EQ(second.summary.skipped_by_resume, 10u);
  EXPECT_FALSE(second.summary.complete());
  EXPECT_EQ(second.failed_seq, 11u);
  EXPECT_EQ(server_->Terminate(), 0);
}

TEST_F(SessionIdentityTest, WithAuthenticationASessionTakesScansOnlyFromTheTokenThatOpenedIt) {
  std::ofstream(dir_.File("admin-token")) << kAdminToken << "\n";
  StartServer({"--admin-token-file", dir_.File("admin-token"), "--hybrid-pass", "off"});
  client::ConnectionOptions as_admin;
  as_admin.token = kAdminToken;
  auto admin_channel = client::CreateChannel(server_->address(), as_admin);
  ASSERT_TRUE(admin_channel.ok());
  ASSERT_TRUE(client::Client(*admin_channel).CreateMap(kMap, "").ok());
  client::AccessClient access(*admin_channel);
  auto a = access.CreateToken({"robot", "r1", {kMap}, 0});
  auto b = access.CreateToken({"robot", "r1", {kMap}, 0});
  ASSERT_TRUE(a.ok() && b.ok());
  auto channel = grpc::CreateChannel(server_->address(), grpc::InsecureChannelCredentials());
  auto ingest = v1::Ingest::NewStub(channel);

  ASSERT_TRUE(StreamScan(ingest.get(), a->token, "r1.own", 1).ok());
  const grpc::Status other = StreamScan(ingest.get(), b->token, "r1.own", 2);
  EXPECT_EQ(other.error_code(), StatusCode::PERMISSION_DENIED) << other.error_message();
  EXPECT_EQ(
      other.error_message(),
      "scan seq 2 of session \"r1.own\": session 'r1.own' of map 'lab' was opened by token '" +
          a->info.token_id + "'; token '" + b->info.token_id +
          "' cannot upload to it (start a new session)");
  const grpc::Status admin = StreamScan(ingest.get(), kAdminToken, "r1.own", 2);
  EXPECT_EQ(admin.error_code(), StatusCode::PERMISSION_DENIED) << admin.error_message();
  EXPECT_TRUE(StreamScan(ingest.get(), a->token, "r1.own", 2).ok());
  EXPECT_EQ(SessionScans(db_, "r1.own"), 2);
  EXPECT_EQ(server_->Terminate(), 0);
}

}  // namespace
}  // namespace hybridmap
