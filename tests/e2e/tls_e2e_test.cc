// TLS and secure-by-default through the real hybridmapd (issue 19). The test makes its own CA and
// certificates with the openssl command: a plaintext client, a client trusting another CA, a
// server certificate that has expired and a missing client certificate under mutual TLS are all
// refused at the handshake (no handler runs: the calls fail UNAVAILABLE, nothing is audited);
// listening beyond loopback without TLS and a token refuses to start unless --insecure.
#include <grpcpp/create_channel.h>
#include <gtest/gtest.h>
#include <signal.h>

#include <cstdio>
#include <fstream>
#include <string>
#include <thread>
#include <vector>

#include "client/access_client.h"
#include "client/client.h"
#include "client/connection.h"
#include "tests/testing/server_process.h"

namespace hybridmap {
namespace {

using testing::RunCommand;
using testing::ServerProcess;
using testing::TempDir;

constexpr char kAdminToken[] = "tls-admin-token-0123456789abcdef";
constexpr int kExitStartup = 3;
constexpr int kTlsRefreshS = 5;  // service::kTlsRefreshIntervalS

// openssl with `args`; false (with a failure) when it fails.
bool OpenSsl(const std::string& args) {
  std::string output;
  const int code = RunCommand({"/bin/sh", "-c", "openssl " + args + " 2>&1"}, &output);
  EXPECT_EQ(code, 0) << "openssl " << args << ":\n" << output;
  return code == 0;
}

// A CA `name`.pem/.key in `dir`.
bool MakeCa(const TempDir& dir, const std::string& name) {
  return OpenSsl("req -x509 -newkey ec -pkeyopt ec_paramgen_curve:prime256v1 -nodes -keyout " +
                 dir.File(name + ".key") + " -out " + dir.File(name + ".pem") +
                 " -days 2 -subj /CN=" + name);
}

// `name`.pem/.key signed by CA `ca`, valid for `days` (negative: already expired), for
// 127.0.0.1 and localhost.
bool MakeCert(const TempDir& dir, const std::string& ca, const std::string& name, int days) {
  std::ofstream(dir.File("san.ext")) << "subjectAltName=IP:127.0.0.1,DNS:localhost\n";
  return OpenSsl("req -newkey ec -pkeyopt ec_paramgen_curve:prime256v1 -nodes -keyout " +
                 dir.File(name + ".key") + " -out " + dir.File(name + ".csr") +
                 " -subj /CN=" + name) &&
         OpenSsl("x509 -req -in " + dir.File(name + ".csr") + " -CA " + dir.File(ca + ".pem") +
                 " -CAkey " + dir.File(ca + ".key") + " -CAcreateserial -out " +
                 dir.File(name + ".pem") + " -days " + std::to_string(days) + " -extfile " +
                 dir.File("san.ext"));
}

class TlsE2ETest : public ::testing::Test {
 protected:
  void SetUp() override {
    ASSERT_TRUE(MakeCa(dir_, "ca"));
    ASSERT_TRUE(MakeCa(dir_, "other-ca"));
    ASSERT_TRUE(MakeCert(dir_, "ca", "server", 2));
    ASSERT_TRUE(MakeCert(dir_, "ca", "expired", -1));
    ASSERT_TRUE(MakeCert(dir_, "ca", "client", 2));
    std::ofstream(dir_.File("admin-token")) << kAdminToken << "\n";
  }

  // hybridmapd with TLS from `cert` (and mutual TLS when `mutual`).
  std::unique_ptr<ServerProcess> Start(const std::string& cert, bool mutual) {
    auto server =
        std::make_unique<ServerProcess>(HYBRIDMAPD_PATH, dir_.File(cert + ".sqlite"), dir_.path());
    std::vector<std::string> args = {
        "--tls-cert",         dir_.File(cert + ".pem"), "--tls-key",     dir_.File(cert + ".key"),
        "--admin-token-file", dir_.File("admin-token"), "--hybrid-pass", "off"};
    if (mutual) {
      args.push_back("--tls-client-ca");
      args.push_back(dir_.File("ca.pem"));
    }
    EXPECT_TRUE(server->Start(0, args));
    return server;
  }

  // ListMaps over a channel with `options`: its status.
  absl::Status ListMaps(const ServerProcess& server, client::ConnectionOptions options) {
    options.token = kAdminToken;
    auto channel = client::CreateChannel(server.address(), options);
    if (!channel.ok()) return channel.status();
    client::ClientOptions short_deadline;
    short_deadline.deadline = std::chrono::milliseconds(3000);
    client::Client c(*channel, short_deadline);
    return c.ListMaps().status();
  }

  // Rows of the server's audit trail, read over `options`.
  size_t AuditRows(const ServerProcess& server, client::ConnectionOptions options) {
    options.token = kAdminToken;
    auto channel = client::CreateChannel(server.address(), options);
    EXPECT_TRUE(channel.ok());
    client::AccessClient access(*channel);
    auto rows = access.ListAudit(0, 0);
    EXPECT_TRUE(rows.ok()) << rows.status();
    return rows.ok() ? rows->size() : 0;
  }

  client::ConnectionOptions Trusting(const std::string& ca) const {
    client::ConnectionOptions options;
    options.tls_ca = dir_.File(ca + ".pem");
    return options;
  }

  TempDir dir_;
};

TEST_F(TlsE2ETest, OnlyAClientTrustingTheServersCaGetsThrough) {
  auto server = Start("server", /*mutual=*/false);
  EXPECT_TRUE(ListMaps(*server, Trusting("ca")).ok());
  const absl::Status plaintext = ListMaps(*server, {});
  EXPECT_EQ(plaintext.code(), absl::StatusCode::kUnavailable) << plaintext;
  const absl::Status wrong_ca = ListMaps(*server, Trusting("other-ca"));
  EXPECT_EQ(wrong_ca.code(), absl::StatusCode::kUnavailable) << wrong_ca;
  // Refused at the handshake: no handler ran, so nothing reached the audit trail.
  EXPECT_EQ(AuditRows(*server, Trusting("ca")), 0u);
}

TEST_F(TlsE2ETest, AnExpiredServerCertificateIsRefusedByTheClient) {
  auto server = Start("expired", /*mutual=*/false);
  const absl::Status expired = ListMaps(*server, Trusting("ca"));
  EXPECT_EQ(expired.code(), absl::StatusCode::kUnavailable) << expired;
}

TEST_F(TlsE2ETest, MutualTlsRefusesAClientWithoutItsCertificate) {
  auto server = Start("server", /*mutual=*/true);
  const absl::Status no_cert = ListMaps(*server, Trusting("ca"));
  EXPECT_EQ(no_cert.code(), absl::StatusCode::kUnavailable) << no_cert;
  client::ConnectionOptions with_cert = Trusting("ca");
  with_cert.tls_cert = dir_.File("client.pem");
  with_cert.tls_key = dir_.File("client.key");
  EXPECT_TRUE(ListMaps(*server, with_cert).ok());
  EXPECT_EQ(AuditRows(*server, with_cert), 0u);
}

// Replaces `to`.pem/.key with `from`'s, each by a rename (what a certificate renewal does).
void Install(const TempDir& dir, const std::string& from, const std::string& to) {
  for (const char* ext : {".key", ".pem"}) {
    std::ifstream in(dir.File(from + ext), std::ios::binary);
    std::ofstream(dir.File(to + ext + ".new"), std::ios::binary) << in.rdbuf();
    ASSERT_EQ(std::rename(dir.File(to + ext + ".new").c_str(), dir.File(to + ext).c_str()), 0);
  }
}

TEST_F(TlsE2ETest, RenewedCertificatesAreServedWithoutDroppingAStreamAndSighupKeepsServing) {
  ASSERT_TRUE(MakeCert(dir_, "other-ca", "renewed", 2));
  Install(dir_, "server", "live");
  auto server = Start("live", /*mutual=*/false);
  client::ConnectionOptions old_trust = Trusting("ca");
  old_trust.token = kAdminToken;
  auto channel = client::CreateChannel(server->address(), old_trust);
  ASSERT_TRUE(channel.ok());
  client::Client watcher(*channel);
  ASSERT_TRUE(watcher.CreateMap("lab", "").ok());
  // A watch open across the renewal: it must end by its duration, not by a dropped connection.
  absl::Status watched;
  std::thread watch([&] {
    client::WatchQuery query;
    query.map_id = "lab";
    query.start_at_latest = true;
    query.duration = std::chrono::milliseconds(2 * 1000 * kTlsRefreshS);
    watched = watcher.WatchMap(query, [](const client::MapEvent&) { return true; });
  });
  EXPECT_EQ(ListMaps(*server, Trusting("other-ca")).code(), absl::StatusCode::kUnavailable);
  Install(dir_, "renewed", "live");
  // The server re-reads its files every kTlsRefreshS; SIGHUP in between changes nothing else.
  ASSERT_EQ(kill(server->pid(), SIGHUP), 0);
  absl::Status renewed = absl::UnknownError("not tried");
  for (int i = 0; i < 4 * kTlsRefreshS && !renewed.ok(); ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(500));
    renewed = ListMaps(*server, Trusting("other-ca"));
  }
  EXPECT_TRUE(renewed.ok()) << renewed;
  watch.join();
  EXPECT_TRUE(watched.ok()) << watched;
  EXPECT_TRUE(server->running());
  EXPECT_EQ(server->Terminate(), 0);
}

// hybridmapd with `args` until it exits or `seconds` pass (then SIGTERM); output in `output`.
int RunDaemon(const std::string& args, int seconds, std::string* output) {
  return RunCommand({"/bin/sh", "-c",
                     "timeout -s TERM " + std::to_string(seconds) + " " +
                         std::string(HYBRIDMAPD_PATH) + " " + args + " 2>&1"},
                    output);
}

TEST_F(TlsE2ETest, BeyondLoopbackItStartsOnlyWithTlsAndATokenOrInsecure) {
  const std::string db = " --hybrid-pass off --db " + dir_.File("exposed.sqlite");
  std::string output;
  EXPECT_EQ(RunDaemon("--listen 0.0.0.0:0" + db, 5, &output), kExitStartup) << output;
  EXPECT_NE(output.find("refusing to listen on 0.0.0.0:0 (beyond loopback) without TLS "
                        "(--tls-cert, --tls-key) and an admin token"),
            std::string::npos)
      << output;
  EXPECT_NE(output.find("--insecure"), std::string::npos) << output;
  const std::string tls =
      " --tls-cert " + dir_.File("server.pem") + " --tls-key " + dir_.File("server.key");
  EXPECT_EQ(RunDaemon("--listen 0.0.0.0:0" + tls + db, 5, &output), kExitStartup) << output;
  EXPECT_NE(output.find("without an admin token"), std::string::npos) << output;
  EXPECT_EQ(RunDaemon("--listen 0.0.0.0:0 --admin-token-file " + dir_.File("admin-token") + db, 5,
                      &output),
            kExitStartup)
      << output;
  EXPECT_NE(output.find("without TLS"), std::string::npos) << output;

  // With both, or with --insecure, it serves (until timeout's SIGTERM: exit 124).
  constexpr int kTimedOut = 124;
  EXPECT_EQ(
      RunDaemon("--listen 0.0.0.0:0 --admin-token-file " + dir_.File("admin-token") + tls + db, 2,
                &output),
      kTimedOut)
      << output;
  EXPECT_NE(output.find("authentication on; transport TLS"), std::string::npos) << output;
  EXPECT_EQ(RunDaemon("--listen 0.0.0.0:0 --insecure" + db, 2, &output), kTimedOut) << output;
  EXPECT_NE(output.find("authentication off"), std::string::npos) << output;
  // A TLS file that cannot be read stops the start, naming it.
  EXPECT_EQ(RunDaemon("--listen 127.0.0.1:0 --tls-cert /nonexistent.pem --tls-key " +
                          dir_.File("server.key") + db,
                      5, &output),
            kExitStartup)
      << output;
  EXPECT_NE(output.find("cannot read --tls-cert /nonexistent.pem"), std::string::npos) << output;
}

}  // namespace
}  // namespace hybridmap
