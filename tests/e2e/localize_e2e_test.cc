// Query.Localize end to end through the real processes: `hybridmap simulate` a map run (the lab,
// route 0, 10 LMS200 stops) → `hybridmap upload --wait-registered` into hybridmapd → localize the
// scans of another run (route 1) at their simulated true poses, through the client library
// and the `hybridmap localize` command; and the error codes.
#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <cmath>
#include <memory>
#include <string>
#include <vector>

#include "client/client.h"
#include "core/draco_codec.h"
#include "io/scan_io.h"
#include "tests/testing/server_process.h"

namespace hybridmap {
namespace {

using testing::RunCommand;
using testing::ServerProcess;
using testing::TempDir;

constexpr double kMaxErrorM = 0.05;
constexpr double kMaxErrorRad = 2.0 * M_PI / 180.0;

double Yaw(const core::Pose& pose) {
  const Eigen::Matrix3d r = pose.rotation.toRotationMatrix();
  return std::atan2(r(1, 0), r(0, 0));
}

// A scan of a simulated run: its file, its true pose (map ← base) and the run's extrinsic.
struct TrueScan {
  std::string file;
  core::Pose truth;
  core::Pose extrinsic;
};

class LocalizeE2ETest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = new TempDir();
    std::string out;
    ASSERT_TRUE(Simulate("map", 0, 10, 3, &out)) << out;
    server_ = new ServerProcess(HYBRIDMAPD_PATH, dir_->File("map.sqlite"), dir_->path());
    ASSERT_TRUE(server_->Start(0, {"--models", "none"}));
    for (const char* map : {"lab", "empty"}) {
      ASSERT_EQ(
          RunCommand({HYBRIDMAP_CLI_PATH, "map", "create", "--server", server_->address(), map},
                     &out),
          0)
          << out;
    }
    ASSERT_EQ(RunCommand({HYBRIDMAP_CLI_PATH, "upload", "--server", server_->address(), "--map",
                          "lab", "--robot", "r1", "--wait-registered", dir_->File("map")},
                         &out),
              0)
        << out;
    scans_ = new std::vector<TrueScan>();
    // Route 1 runs along route 0 the other way, its stops elsewhere: the mapped part of the lab.
    for (const auto& [route, stops] : {std::pair{1, 8}}) {
      const std::string run = "route" + std::to_string(route);
      ASSERT_TRUE(Simulate(run, route, stops, 10 + route, &out)) << out;
      ASSERT_TRUE(ReadRun(dir_->File(run), scans_));
    }
    client_ = new client::Client(client::CreateChannel(server_->address()));
  }
  static void TearDownTestSuite() {
    delete client_;
    if (server_ != nullptr) {
      EXPECT_EQ(server_->Terminate(), 0);
    }
    delete server_;
    delete scans_;
    delete dir_;
  }
  void SetUp() override {
    if (client_ == nullptr) GTEST_SKIP() << "the shared set-up failed in SetUpTestSuite";
  }

  static bool Simulate(const std::string& name, int route, int stops, int seed, std::string* out) {
    return RunCommand({HYBRIDMAP_CLI_PATH, "simulate", "--scene",
                       HYBRIDMAP_SOURCE_DIR "/sim/scenes/lab.json", "--sensor", "lms200", "--robot",
                       std::to_string(route), "--stops", std::to_string(stops), "--seed",
                       std::to_string(seed), "--threads", "2", "--out", dir_->File(name)},
                      out) == 0;
  }
  static bool ReadRun(const std::string& run, std::vector<TrueScan>* scans) {
    auto files = io::ListScanFiles(run);
    auto truth = io::ReadTumFile(run + "/groundtruth.txt");
    auto extrinsic = io::ReadExtrinsicFile(run + "/extrinsic.txt");
    if (!files.ok() || !truth.ok() || !extrinsic.ok() || files->size() != truth->size()) {
      ADD_FAILURE() << "cannot read the run " << run;
      return false;
    }
    for (size_t i = 0; i < files->size(); ++i) {
      scans->push_back({(*files)[i], (*truth)[i].pose, *extrinsic});
    }
    return true;
  }
  static client::LocalizeQuery QueryFor(const TrueScan& scan, const std::string& map = "lab") {
    client::LocalizeQuery query;
    query.map_id = map;
    query.extrinsic = scan.extrinsic;
    absl::StatusOr<core::PointCloud> cloud = io::ReadScanFile(scan.file);
    EXPECT_TRUE(cloud.ok()) << cloud.status();
    if (cloud.ok()) {
      absl::StatusOr<core::EncodedCloud> encoded = core::EncodeDraco(*cloud, {});
      EXPECT_TRUE(encoded.ok());
      if (encoded.ok()) query.scan = *encoded;
    }
    return query;
  }
  static bool Right(const client::LocalizeResult& r, const core::Pose& truth) {
    const double d = (r.pose.translation - truth.translation).head<2>().norm();
    const double a = std::abs(std::remainder(Yaw(r.pose) - Yaw(truth), 2.0 * M_PI));
    return d <= kMaxErrorM && a <= kMaxErrorRad;
  }

  static TempDir* dir_;
  static ServerProcess* server_;
  static std::vector<TrueScan>* scans_;
  static client::Client* client_;
};

TempDir* LocalizeE2ETest::dir_ = nullptr;
ServerProcess* LocalizeE2ETest::server_ = nullptr;
std::vector<TrueScan>* LocalizeE2ETest::scans_ = nullptr;
client::Client* LocalizeE2ETest::client_ = nullptr;

TEST_F(LocalizeE2ETest, ScansOfOtherRoutesAreFoundAtTheirTruePosesUniquely) {
  int right_unique = 0;
  for (size_t i = 0; i < scans_->size(); ++i) {
    const TrueScan& scan = (*scans_)[i];
    absl::StatusOr<client::LocalizeResult> r = client_->Localize(QueryFor(scan));
    ASSERT_TRUE(r.ok()) << r.status();
    const bool right = Right(*r, scan.truth);
    EXPECT_TRUE(right || !r->unique)
        << "a wrong pose marked unique: scan " << i << " at (" << r->pose.translation.x() << ", "
        << r->pose.translation.y() << ", " << Yaw(r->pose) << "), truth ("
        << scan.truth.translation.x() << ", " << scan.truth.translation.y() << ", "
        << Yaw(scan.truth) << "), score " << r->score << ", runner-up " << r->runner_up_score;
    right_unique += right && r->unique;
    EXPECT_GT(r->version, 0);
    // Built once, then cached (the hybrid pass's versions do not change the points).
    EXPECT_EQ(r->grid_built, i == 0);
    // The covariance is a covariance: symmetric, positive variances.
    EXPECT_TRUE(r->covariance.isApprox(r->covariance.transpose()));
    EXPECT_GT(r->covariance(0, 0), 0.0);
    EXPECT_GT(r->covariance(2, 2), 0.0);
  }
  EXPECT_EQ(right_unique, static_cast<int>(scans_->size()));
}

TEST_F(LocalizeE2ETest, AGuessRestrictsTheSearchToItsWindow) {
  const TrueScan& scan = scans_->front();
  client::LocalizeQuery near = QueryFor(scan);
  core::Pose guess = scan.truth;
  guess.translation += Eigen::Vector3d(0.3, -0.2, 0.0);
  near.guess = guess;
  near.sigma_xy_m = 0.2;
  near.sigma_yaw_rad = 0.1;
  absl::StatusOr<client::LocalizeResult> r = client_->Localize(near);
  ASSERT_TRUE(r.ok()) << r.status();
  EXPECT_TRUE(r->unique);
  EXPECT_TRUE(Right(*r, scan.truth));
  // A guess 4 m off with a 0.2 m sigma cannot reach the truth: no unique answer there.
  client::LocalizeQuery far = near;
  guess.translation += Eigen::Vector3d(4.0, 0.0, 0.0);
  far.guess = guess;
  r = client_->Localize(far);
  ASSERT_TRUE(r.ok()) << r.status();
  EXPECT_FALSE(r->unique && Right(*r, scan.truth));
  EXPECT_GT((r->pose.translation - scan.truth.translation).head<2>().norm(), 3.0);
}

TEST_F(LocalizeE2ETest, ErrorsHaveTheirCodes) {
  const TrueScan& scan = scans_->front();
  EXPECT_EQ(client_->Localize(QueryFor(scan, "nosuchmap")).status().code(),
            absl::StatusCode::kNotFound);
  const absl::Status empty = client_->Localize(QueryFor(scan, "empty")).status();
  EXPECT_EQ(empty.code(), absl::StatusCode::kFailedPrecondition) << empty;
  client::LocalizeQuery bad_sigma = QueryFor(scan);
  bad_sigma.guess = scan.truth;
  bad_sigma.sigma_xy_m = -1.0;
  bad_sigma.sigma_yaw_rad = 0.1;
  const absl::Status sigma = client_->Localize(bad_sigma).status();
  EXPECT_EQ(sigma.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(sigma.message().find("sigma_xy_m"), std::string::npos) << sigma;
  client::LocalizeQuery garbage = QueryFor(scan);
  garbage.scan.bytes = "not draco";
  const absl::Status data = client_->Localize(garbage).status();
  EXPECT_EQ(data.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(data.message().find("data"), std::string::npos) << data;
  client::LocalizeQuery bad_version = QueryFor(scan);
  bad_version.version = 1000000;
  EXPECT_EQ(client_->Localize(bad_version).status().code(), absl::StatusCode::kOutOfRange);
  // The server is still up and answers.
  EXPECT_TRUE(client_->Localize(QueryFor(scan)).ok());
}

TEST_F(LocalizeE2ETest, TheCommandPrintsThePoseAndFailsClearly) {
  const TrueScan& scan = scans_->back();
  std::string out;
  ASSERT_EQ(
      RunCommand({HYBRIDMAP_CLI_PATH, "localize", "--server", server_->address(), "--map", "lab",
                  "--extrinsic", dir_->File("route1/extrinsic.txt"), scan.file, "--json"},
                 &out),
      0)
      << out;
  EXPECT_NE(out.find("\"unique\": true"), std::string::npos) << out;
  EXPECT_NE(out.find("\"covariance\": ["), std::string::npos) << out;
  const double x = scan.truth.translation.x();
  const size_t at = out.find("\"x\": ");
  ASSERT_NE(at, std::string::npos);
  EXPECT_NEAR(std::stod(out.substr(at + 5)), x, kMaxErrorM) << out;
  EXPECT_EQ(RunCommand({HYBRIDMAP_CLI_PATH, "localize", "--server", server_->address(), "--map",
                        "nosuchmap", scan.file},
                       &out),
            1);
  EXPECT_EQ(RunCommand({HYBRIDMAP_CLI_PATH, "localize", "--server", server_->address(), "--map",
                        "lab", "--guess", "1,2", "--sigma", "0.5,10", scan.file},
                       &out),
            2);
}

}  // namespace
}  // namespace hybridmap
