#include "mapping/registration/scan_registrar.h"

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <vector>

#include "gtest/gtest.h"
#include "mapping/geometry/ate.h"
#include "mapping/registration/preprocess.h"
#include "mapping/testing/synthetic_room.h"

namespace hybridmap::mapping {
namespace {

using testing::MakeLabRoom;
using testing::PlanarPose;
using testing::ScanRoom;

constexpr double kDeg = M_PI / 180.0;

// The LMS200 sits 0.4 m above the base, looking forward.
core::Pose Extrinsic() {
  core::Pose extrinsic;
  extrinsic.translation = {0.1, 0.0, 0.4};
  return extrinsic;
}

core::Pose Perturb(const core::Pose& pose, const Eigen::Vector3d& dt, double yaw, double roll) {
  core::Pose out = pose;
  out.translation += dt;
  out.rotation = (pose.rotation * Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitZ()) *
                  Eigen::AngleAxisd(roll, Eigen::Vector3d::UnitX()))
                     .normalized();
  return out;
}

std::unique_ptr<ScanRegistrar> MakeRegistrar(const ScanRegistrarOptions& options) {
  absl::StatusOr<std::unique_ptr<ScanRegistrar>> registrar = ScanRegistrar::Create(options);
  EXPECT_TRUE(registrar.ok()) << registrar.status();
  return registrar.ok() ? std::move(*registrar) : nullptr;
}

TEST(OptionsTest, ParsesMethodsAndRejectsUnknownOnes) {
  EXPECT_EQ(*ParseRegistrationMethod("ndt"), RegistrationMethod::kNdt);
  EXPECT_EQ(*ParseRegistrationMethod("icp"), RegistrationMethod::kPointToPlaneIcp);
  EXPECT_EQ(*ParseRegistrationMethod("gicp"), RegistrationMethod::kGicp);
  EXPECT_FALSE(ParseRegistrationMethod("NDT2").ok());
}

TEST(OptionsTest, ValidationNamesTheBadField) {
  ScanRegistrarOptions options;
  EXPECT_TRUE(ValidateOptions(options).ok());
  options.preprocess.voxel_leaf_m = 0.0;
  const absl::Status status = ValidateOptions(options);
  EXPECT_EQ(status.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(status.message().find("voxel_leaf_m"), std::string::npos) << status;
  EXPECT_FALSE(ScanRegistrar::Create(options).ok());
  for (int threads : {0, -1, kMaxRegistrationThreads + 1}) {
    ScanRegistrarOptions bad;
    bad.threads = threads;
    const absl::Status s = ValidateOptions(bad);
    EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument) << threads;
    EXPECT_NE(s.message().find("threads"), std::string::npos) << s;
  }
}

class ScanRegistrarTest : public ::testing::TestWithParam<RegistrationMethod> {
 protected:
  // A map from one stop at `first_`, then a scan from `second_` with a guess off by `guess_dt`,
  // `guess_yaw` and `guess_roll`.
  ScanResult RegisterPerturbed(const ScanRegistrarOptions& options, const Eigen::Vector3d& dt,
                               double yaw, double roll) {
    registrar_ = MakeRegistrar(options);
    const testing::SensorModel model = testing::Lms200Stop();
    const core::Pose first = PlanarPose(3.0, 2.5, 0.2);
    const absl::StatusOr<ScanResult> defined =
        registrar_->AddScan(ScanRoom(room_, first * Extrinsic(), model, 1), first, Extrinsic());
    EXPECT_TRUE(defined.ok());
    EXPECT_TRUE(defined->defined_map);
    EXPECT_EQ(defined->status, ScanStatus::kRegistered);
    EXPECT_GT(defined->map_points.size(), 1000u);
    const core::Pose guess = Perturb(second_, dt, yaw, roll);
    const absl::StatusOr<ScanResult> result =
        registrar_->AddScan(ScanRoom(room_, second_ * Extrinsic(), model, 2), guess, Extrinsic());
    EXPECT_TRUE(result.ok()) << result.status();
    return *result;
  }

  testing::Room room_ = MakeLabRoom();
  core::Pose second_ = PlanarPose(3.9, 3.1, 0.45);
  std::unique_ptr<ScanRegistrar> registrar_;
};

TEST_P(ScanRegistrarTest, RecoversAKnownPerturbation) {
  ScanRegistrarOptions options = Lms200Options();
  options.method = GetParam();
  const ScanResult result = RegisterPerturbed(options, {0.08, -0.06, 0.03}, 2.5 * kDeg, 0.5 * kDeg);
  ASSERT_EQ(result.status, ScanStatus::kRegistered)
      << UnregisteredReasonName(result.reason) << ": " << result.detail;
  const double dt = (result.pose.translation - second_.translation).norm();
  const double dr = RotationAngleRad(result.pose.rotation, second_.rotation) / kDeg;
  std::printf("%s: error %.4f m / %.4f deg, %s, pre %.1f submap %.1f reg %.1f ms\n",
              RegistrationMethodName(GetParam()), dt, dr, result.detail.c_str(),
              result.times_ms.preprocess, result.times_ms.submap, result.times_ms.registration);
  EXPECT_LT(dt, 0.01);
  EXPECT_LT(dr, 0.2);
  EXPECT_GT(result.correction_m, 0.05);
  EXPECT_FALSE(result.map_points.empty());
  EXPECT_GT(result.iterations, 0);
}

TEST_P(ScanRegistrarTest, CorrectionBeyondTheBoundIsRejected) {
  ScanRegistrarOptions options = Lms200Options();
  options.method = GetParam();
  options.max_correction_m = 0.05;  // the 10 cm error below is found, and refused
  const ScanResult result = RegisterPerturbed(options, {0.10, 0.0, 0.0}, 0.0, 0.0);
  EXPECT_EQ(result.status, ScanStatus::kUnregistered);
  EXPECT_EQ(result.reason, UnregisteredReason::kCorrectionTooLarge) << result.detail;
  EXPECT_TRUE(result.map_points.empty());
  EXPECT_TRUE(result.pose.translation.isApprox(result.guess.translation));
}

TEST_P(ScanRegistrarTest, AWildGuessIsMarkedUnregistered) {
  ScanRegistrarOptions options = Lms200Options();
  options.method = GetParam();
  // The default overlap threshold: wrong alignments in a room of planes still find 40 % inliers
  // (floor, ceiling), a correct one here 87 %. Lms200Options' 0.35 trades this for new areas.
  options.min_inlier_ratio = ScanRegistrarOptions().min_inlier_ratio;
  const ScanResult result = RegisterPerturbed(options, {1.5, -1.0, 0.0}, 40 * kDeg, 0.0);
  const double error = (result.pose.translation - second_.translation).norm();
  std::printf("wild guess, %s: %s, %s, error %.3f m\n", RegistrationMethodName(GetParam()),
              UnregisteredReasonName(result.reason), result.detail.c_str(), error);
  EXPECT_EQ(result.status, ScanStatus::kUnregistered) << result.detail;
  EXPECT_NE(result.reason, UnregisteredReason::kNone);
  EXPECT_TRUE(result.map_points.empty());
  EXPECT_TRUE(result.pose.translation.isApprox(result.guess.translation));
}

// Two robots in one map: session "b" joins the map session "a" built. Its guess is its own
// odometry (a pose in the map frame), never re-anchored on session a's correction; a's next scan
// is still re-anchored on a's own last scan. Before sessions had anchors of their own, b's guess
// was a's corrected pose moved by a's odometry inverse times b's: metres off.
TEST(SessionsTest, EachSessionIsReanchoredOnItsOwnScansOnly) {
  const testing::Room room = MakeLabRoom();
  const testing::SensorModel model = testing::Lms200Stop();
  std::unique_ptr<ScanRegistrar> registrar = MakeRegistrar(Lms200Options());
  const core::Pose first = PlanarPose(3.0, 2.5, 0.2);
  ASSERT_TRUE(
      registrar->AddScan(ScanRoom(room, first * Extrinsic(), model, 1), first, Extrinsic(), {"a"})
          ->defined_map);
  const core::Pose a2 = PlanarPose(3.9, 3.1, 0.45);
  const core::Pose a2_odometry = Perturb(a2, {0.15, -0.10, 0.0}, 3.0 * kDeg, 0.0);
  const absl::StatusOr<ScanResult> ra = registrar->AddScan(
      ScanRoom(room, a2 * Extrinsic(), model, 2), a2_odometry, Extrinsic(), {"a"});
  ASSERT_TRUE(ra.ok());
  ASSERT_EQ(ra->status, ScanStatus::kRegistered) << ra->detail;
  EXPECT_LT((ra->pose.translation - a2.translation).norm(), 0.01);

  const core::Pose b = PlanarPose(4.6, 2.0, -0.3);
  const absl::StatusOr<ScanResult> rb =
      registrar->AddScan(ScanRoom(room, b * Extrinsic(), model, 3), b, Extrinsic(), {"b"});
  ASSERT_TRUE(rb.ok());
  EXPECT_TRUE(rb->joined);
  EXPECT_LT((rb->guess.translation - b.translation).norm(), 1e-9);
  EXPECT_LT(RotationAngleRad(rb->guess.rotation, b.rotation), 1e-9);
  ASSERT_EQ(rb->status, ScanStatus::kRegistered) << rb->detail;
  EXPECT_LT((rb->pose.translation - b.translation).norm(), 0.01);

  // a's next guess: a's corrected pose moved by a's own odometry since, whatever b did.
  const core::Pose a3 = PlanarPose(3.4, 3.3, 0.6);
  const core::Pose a3_odometry = a2_odometry * (a2.Inverse() * a3);
  const absl::StatusOr<ScanResult> ra3 = registrar->AddScan(
      ScanRoom(room, a3 * Extrinsic(), model, 4), a3_odometry, Extrinsic(), {"a"});
  ASSERT_TRUE(ra3.ok());
  const core::Pose expected = ra->pose * (a2_odometry.Inverse() * a3_odometry);
  EXPECT_LT((ra3->guess.translation - expected.translation).norm(), 1e-6);
  EXPECT_FALSE(ra3->joined);
  EXPECT_EQ(ra3->status, ScanStatus::kRegistered) << ra3->detail;
}

// Stop-and-scan, a guess more uncertain than the widest correlative search (a robot joining with
// join_sigma_m 0.8 m / join_sigma_rad 1 rad: a gate of 4.5 m at every heading): the global search
// within the gate places it 2.2 m and 25° from its guess (relocate_beyond_window); without it, or
// with a gate wider than relocate_max_gate_m, the scan is refused. In a bare rectangular room,
// whose half-turn fits as well, it is refused, never placed.
ScanResult JoinFarFromTheGuess(const testing::Room& room, const ScanRegistrarOptions& options,
                               const core::Pose& truth) {
  const testing::SensorModel model = testing::Lms200Stop();
  std::unique_ptr<ScanRegistrar> registrar = MakeRegistrar(options);
  const core::Pose first = PlanarPose(3.0, 2.5, 0.2);
  EXPECT_TRUE(
      registrar->AddScan(ScanRoom(room, first * Extrinsic(), model, 1), first, Extrinsic(), {"a"})
          ->defined_map);
  const core::Pose guess = Perturb(truth, {-2.0, 0.9, 0.0}, 25.0 * kDeg, 0.0);
  const absl::StatusOr<ScanResult> result =
      registrar->AddScan(ScanRoom(room, truth * Extrinsic(), model, 2), guess, Extrinsic(), {"b"});
  EXPECT_TRUE(result.ok()) << result.status();
  return result.ok() ? *result : ScanResult();
}

TEST(RelocateTest, AGuessBeyondTheWidestSearchIsPlacedByTheGlobalSearchOrRefused) {
  ScanRegistrarOptions options = Lms200Options();
  options.join_sigma_m = 0.8;
  options.join_sigma_rad = 1.0;
  const core::Pose truth = PlanarPose(5.6, 1.9, -0.4);

  const ScanResult placed = JoinFarFromTheGuess(MakeLabRoom(), options, truth);
  ASSERT_EQ(placed.status, ScanStatus::kRegistered) << placed.detail;
  EXPECT_NE(placed.detail.find("the guess moved there"), std::string::npos) << placed.detail;
  EXPECT_GT(placed.localise_score, 0.5);
  EXPECT_LT((placed.pose.translation - truth.translation).norm(), 0.02) << placed.detail;
  EXPECT_LT(RotationAngleRad(placed.pose.rotation, truth.rotation), 0.3 * kDeg) << placed.detail;
  EXPECT_LT((placed.guess.translation - truth.translation).norm(), 0.15);  // the moved guess

  ScanRegistrarOptions off = options;
  off.relocate_beyond_window = false;
  ScanRegistrarOptions narrow = options;
  narrow.relocate_max_gate_m = 4.0;
  for (const ScanRegistrarOptions& o : {off, narrow}) {
    const ScanResult refused = JoinFarFromTheGuess(MakeLabRoom(), o, truth);
    EXPECT_EQ(refused.status, ScanStatus::kUnregistered);
    EXPECT_EQ(refused.reason, UnregisteredReason::kAmbiguous);
    EXPECT_NE(refused.detail.find("more than the correlative search covers"), std::string::npos)
        << refused.detail;
    EXPECT_EQ(refused.detail.find("global search"), std::string::npos) << refused.detail;
  }

  const ScanResult bare = JoinFarFromTheGuess(testing::Room(), options, truth);
  std::printf("placed: %s\nbare room: %s\n", placed.detail.c_str(), bare.detail.c_str());
  EXPECT_EQ(bare.status, ScanStatus::kUnregistered) << bare.detail;
  EXPECT_EQ(bare.reason, UnregisteredReason::kAmbiguous) << bare.detail;
  EXPECT_NE(bare.detail.find("global search within it"), std::string::npos) << bare.detail;
  EXPECT_TRUE(bare.map_points.empty());
}

// A map shared by robots with different sensors: each scan is preprocessed and registered with
// its own sensor's options (ScanContext::profile), while the map-wide fields follow the map's.
TEST(SensorProfilesTest, EachScanUsesItsSensorsOptions) {
  ScanRegistrarOptions camera = Sr4000Options();
  camera.submap_leaf_m = 0.05;  // map-wide: replaced by the map's
  absl::StatusOr<std::unique_ptr<ScanRegistrar>> created =
      ScanRegistrar::Create(Lms200Options(), {camera});
  ASSERT_TRUE(created.ok()) << created.status();
  ScanRegistrar& registrar = **created;
  ASSERT_EQ(registrar.profiles(), 2);
  EXPECT_EQ(registrar.options(1).submap_leaf_m, Lms200Options().submap_leaf_m);
  EXPECT_EQ(registrar.options(1).preprocess.max_range_m, camera.preprocess.max_range_m);

  const testing::Room room = MakeLabRoom();
  const testing::SensorModel model = testing::Lms200Stop();
  const core::Pose first = PlanarPose(3.0, 2.5, 0.2);
  const core::PointCloud first_scan = ScanRoom(room, first * Extrinsic(), model, 1);
  const absl::StatusOr<ScanResult> r0 =
      registrar.AddScan(first_scan, first, Extrinsic(), {"a", false, false, 0});
  ASSERT_TRUE(r0.ok() && r0->defined_map);
  EXPECT_EQ(r0->preprocessed_points, Preprocess(first_scan, Lms200Options().preprocess).size());

  // Robot b's scans go through the camera's profile: its 10 m range, its acceptance.
  const core::Pose b = PlanarPose(3.6, 2.8, 0.35);
  const core::PointCloud b_scan = ScanRoom(room, b * Extrinsic(), model, 2);
  const size_t within_camera_range = Preprocess(b_scan, camera.preprocess).size();
  ASSERT_LT(within_camera_range, Preprocess(b_scan, Lms200Options().preprocess).size());
  const absl::StatusOr<ScanResult> rb = registrar.AddScan(
      b_scan, Perturb(b, {0.03, -0.02, 0.0}, 0.5 * kDeg, 0.0), Extrinsic(), {"b", false, false, 1});
  ASSERT_TRUE(rb.ok()) << rb.status();
  EXPECT_EQ(rb->preprocessed_points, within_camera_range);
  ASSERT_EQ(rb->status, ScanStatus::kRegistered) << rb->detail;
  EXPECT_LT((rb->pose.translation - b.translation).norm(), 0.01) << rb->detail;

  for (const int bad : {-1, 2}) {
    const absl::StatusOr<ScanResult> r =
        registrar.AddScan(b_scan, b, Extrinsic(), {"b", false, false, bad});
    EXPECT_EQ(r.status().code(), absl::StatusCode::kInvalidArgument) << bad;
  }
  ScanRegistrarOptions invalid = Sr4000Options();
  invalid.max_correction_m = -1.0;
  const absl::StatusOr<std::unique_ptr<ScanRegistrar>> refused =
      ScanRegistrar::Create(Lms200Options(), {invalid});
  ASSERT_EQ(refused.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(refused.status().message().find("sensor profile 1"), std::string::npos)
      << refused.status();
}

INSTANTIATE_TEST_SUITE_P(Methods, ScanRegistrarTest,
                         ::testing::Values(RegistrationMethod::kNdt,
                                           RegistrationMethod::kPointToPlaneIcp,
                                           RegistrationMethod::kGicp),
                         [](const ::testing::TestParamInfo<RegistrationMethod>& param_info) {
                           return std::string(RegistrationMethodName(param_info.param));
                         });

TEST(ScanRegistrarBasicsTest, TooFewPointsAndBadPoses) {
  std::unique_ptr<ScanRegistrar> registrar = MakeRegistrar(ScanRegistrarOptions());
  core::PointCloud tiny;
  tiny.points = {{1, 0, 0}, {0, 1, 0}};
  absl::StatusOr<ScanResult> result = registrar->AddScan(tiny, core::Pose(), core::Pose());
  ASSERT_TRUE(result.ok());
  EXPECT_EQ(result->reason, UnregisteredReason::kTooFewPoints);
  core::Pose bad;
  bad.translation.x() = std::nan("");
  EXPECT_EQ(registrar->AddScan(tiny, bad, core::Pose()).status().code(),
            absl::StatusCode::kInvalidArgument);
}

// What a forward-looking ToF camera sees in a corridor: its two walls (y = ±1.2 m, every 2 cm)
// from 2.9 to 5 m ahead, 0.5–2.3 m above the floor, and the floor from 4.6 m on; sensor frame,
// the sensor `sensor_x` along the corridor (z up, looking along +x, 1.4 m above the floor).
core::PointCloud CorridorView(const core::Pose& sensor) {
  const Eigen::Isometry3d map_to_sensor = sensor.ToIsometry().inverse();
  core::PointCloud cloud;
  const double x0 = sensor.translation.x();
  for (double x = x0 + 2.9; x <= x0 + 5.0; x += 0.02) {
    for (double z = 0.5; z <= 2.3; z += 0.02) {
      for (double y : {-1.2, 1.2}) {
        cloud.points.push_back((map_to_sensor * Eigen::Vector3d(x, y, z)).cast<float>());
      }
    }
    for (double y = -1.2; y <= 1.2 && x >= x0 + 4.6; y += 0.02) {
      cloud.points.push_back((map_to_sensor * Eigen::Vector3d(x, y, 0.0)).cast<float>());
    }
  }
  return cloud;
}

// With the odometry prior, the corridor's length (which nothing in view observes) keeps the
// odometry while the observed directions (across, heading) are corrected from the walls; the
// result neither slides towards the end of the known walls nor stays at a wrong heading.
TEST(OdometryPriorTest, CorridorLengthKeepsTheOdometryWhileAcrossAndHeadingAreCorrected) {
  ScanRegistrarOptions options = Sr4000Options();
  std::unique_ptr<ScanRegistrar> registrar = MakeRegistrar(options);
  core::Pose extrinsic;
  extrinsic.translation = {0.0, 0.0, 1.4};
  core::Pose truth;  // base at the origin, looking along +x
  ASSERT_TRUE(registrar->AddScan(CorridorView(truth * extrinsic), truth, extrinsic).ok());

  core::Pose truth1 = truth;
  truth1.translation.x() = 0.1;
  // Odometry: 3 cm too far along, 2 cm to the left, 0.8° to the left.
  const core::Pose odometry1 = Perturb(truth1, {0.03, 0.02, 0.0}, 0.8 * kDeg, 0.0);
  absl::StatusOr<ScanResult> r =
      registrar->AddScan(CorridorView(truth1 * extrinsic), odometry1, extrinsic);
  ASSERT_TRUE(r.ok()) << r.status();
  EXPECT_EQ(r->status, ScanStatus::kRegistered) << r->detail;
  const Eigen::Vector3d error = r->pose.translation - truth1.translation;
  EXPECT_NEAR(error.x(), 0.03, 0.01) << r->detail;  // unobserved: the odometry's
  EXPECT_NEAR(error.y(), 0.0, 0.005) << r->detail;
  EXPECT_NEAR(error.z(), 0.0, 0.005) << r->detail;
  EXPECT_LT(RotationAngleRad(r->pose.rotation, truth1.rotation), 0.1 * kDeg) << r->detail;

  // Without the prior the same scan is free to move along the corridor (measured: NDT slides
  // 17 cm back towards the end of the known walls). The point-to-plane ICP stages meet a
  // singular system here; that once gave a NaN step and PCL aborted the process: the pose must
  // come back finite, for every method.
  options.odometry_prior = false;
  options.planar_odometry = false;
  for (RegistrationMethod method : {RegistrationMethod::kNdt, RegistrationMethod::kPointToPlaneIcp,
                                    RegistrationMethod::kGicp}) {
    options.method = method;
    std::unique_ptr<ScanRegistrar> plain = MakeRegistrar(options);
    ASSERT_TRUE(plain->AddScan(CorridorView(truth * extrinsic), truth, extrinsic).ok());
    absl::StatusOr<ScanResult> p =
        plain->AddScan(CorridorView(truth1 * extrinsic), odometry1, extrinsic);
    ASSERT_TRUE(p.ok()) << p.status();
    EXPECT_TRUE(p->pose.translation.allFinite() && p->pose.rotation.coeffs().allFinite());
    std::printf("corridor: prior x error %.4f m (odometry 0.03), %s without it %.4f m\n", error.x(),
                RegistrationMethodName(method), p->pose.translation.x() - truth1.translation.x());
  }
}

TEST(OdometryPriorTest, PlanarOdometryKeepsHeightRollAndPitchOfTheOdometry) {
  ScanRegistrarOptions options = Sr4000Options();
  options.odometry_prior = false;  // isolate the guess
  std::unique_ptr<ScanRegistrar> registrar = MakeRegistrar(options);
  core::Pose extrinsic;
  extrinsic.translation = {0.0, 0.0, 1.4};
  // The first scan defines the map at a tilted, raised pose (its odometry said so).
  const core::Pose tilted = Perturb(core::Pose(), {0.0, 0.0, 0.05}, 0.0, 2.0 * kDeg);
  ASSERT_TRUE(registrar->AddScan(CorridorView(core::Pose() * extrinsic), tilted, extrinsic).ok());
  // The next odometry pose is level at z = 0 and 10 cm ahead, turned by 1°.
  core::Pose odometry = Perturb(core::Pose(), {0.1, 0.0, 0.0}, 1.0 * kDeg, 0.0);
  absl::StatusOr<ScanResult> r =
      registrar->AddScan(CorridorView(odometry * extrinsic), odometry, extrinsic);
  ASSERT_TRUE(r.ok()) << r.status();
  // The re-anchored guess carries x, y and yaw from the anchor but z, roll, pitch from the
  // odometry.
  EXPECT_NEAR(r->guess.translation.z(), 0.0, 1e-9);
  const Eigen::Vector3d up = r->guess.rotation * Eigen::Vector3d::UnitZ();
  EXPECT_NEAR(up.z(), 1.0, 1e-9);
  const Eigen::Vector3d forward = r->guess.rotation * Eigen::Vector3d::UnitX();
  EXPECT_NEAR(std::atan2(forward.y(), forward.x()), 1.0 * kDeg, 1e-9);
}

// A camera that pitches while the base stays level (a jolt, a soft mount): each frame's
// registration corrects some pitch about the sensor. Levelling the result about the base would
// move the base along the corridor by the mast's 1.4 m times that pitch (here 4.3 mm, checked
// with the old levelling), and the next guess would start from there. In the lab run the
// estimate fell behind along the corridors by 1–2 mm per frame that way (0.32 m ATE with the
// exact odometry, 0.16 m after the fix).
TEST(OdometryPriorTest, PlanarOdometryLevelsAboutTheSensor) {
  std::unique_ptr<ScanRegistrar> registrar = MakeRegistrar(Sr4000Options());
  core::Pose extrinsic;
  extrinsic.translation = {0.0, 0.0, 1.4};
  constexpr int kFrames = 20;
  constexpr double kPitch = 0.3 * kDeg;  // the camera's, nose up; the odometry says level
  const Eigen::AngleAxisd pitch(-kPitch, Eigen::Vector3d::UnitY());
  double max_pitch_correction = 0.0;
  for (int frame = 0; frame < kFrames; ++frame) {
    core::Pose truth;  // level, 10 cm per frame along the corridor: exactly the odometry
    truth.translation.x() = 0.1 * frame;
    core::Pose camera = truth * extrinsic;
    if (frame > 0) camera.rotation = (camera.rotation * pitch).normalized();
    absl::StatusOr<ScanResult> r = registrar->AddScan(CorridorView(camera), truth, extrinsic);
    ASSERT_TRUE(r.ok()) << r.status();
    ASSERT_EQ(r->status, ScanStatus::kRegistered) << "frame " << frame << ": " << r->detail;
    max_pitch_correction = std::max(max_pitch_correction, r->correction_rad);
    // Reported, inserted and carried on level at the odometry's height, where the sensor was.
    EXPECT_NEAR(r->pose.translation.z(), 0.0, 1e-6) << "frame " << frame;
    EXPECT_NEAR((r->pose.rotation * Eigen::Vector3d::UnitZ()).z(), 1.0, 1e-9) << "frame " << frame;
    EXPECT_NEAR(r->pose.translation.x(), truth.translation.x(), 0.002)
        << "frame " << frame << ": " << r->detail;
    EXPECT_NEAR(r->pose.translation.y(), 0.0, 0.002) << "frame " << frame << ": " << r->detail;
  }
  // The registration did see the pitch (else the test shows nothing): 1.4 m × this per frame
  // would have been carried on.
  EXPECT_GT(max_pitch_correction, 0.2 * kPitch);
}

// A drifting stop-and-scan run through the synthetic room, registered scan by scan.
struct RunFigures {
  TrajectoryError registered;
  TrajectoryError odometry;
  int unregistered = 0;
  double mean_total_ms = 0.0;
  StageTimesMs mean_ms;
  std::vector<core::Pose> estimate;
};

RunFigures RunSynthetic(const ScanRegistrarOptions& options, const testing::SensorModel& model,
                        const std::vector<core::Pose>& truth, const core::Pose& extrinsic) {
  const testing::Room room = MakeLabRoom();
  const std::vector<core::Pose> odometry = DriftOdometry(truth, testing::DriftModel());
  std::unique_ptr<ScanRegistrar> registrar = MakeRegistrar(options);
  std::vector<core::Pose> estimate;
  RunFigures figures;
  for (size_t i = 0; i < truth.size(); ++i) {
    const absl::StatusOr<ScanResult> result = registrar->AddScan(
        ScanRoom(room, truth[i] * extrinsic, model, static_cast<uint32_t>(100 + i)), odometry[i],
        extrinsic);
    EXPECT_TRUE(result.ok());
    if (result->status != ScanStatus::kRegistered) {
      ++figures.unregistered;
      std::printf("scan %zu unregistered: %s %s\n", i, UnregisteredReasonName(result->reason),
                  result->detail.c_str());
    }
    figures.mean_total_ms += result->times_ms.total / truth.size();
    figures.mean_ms.preprocess += result->times_ms.preprocess / truth.size();
    figures.mean_ms.submap += result->times_ms.submap / truth.size();
    figures.mean_ms.registration += result->times_ms.registration / truth.size();
    figures.mean_ms.insert += result->times_ms.insert / truth.size();
    estimate.push_back(result->pose);
  }
  figures.registered = *ComputeTrajectoryError(estimate, truth);
  figures.odometry = *ComputeTrajectoryError(odometry, truth);
  figures.estimate = std::move(estimate);
  return figures;
}

TEST(SyntheticRunTest, TenLms200StopsWithDefaultDrift) {
  std::vector<core::Pose> truth;
  // A loop of ten stops, ~1 m apart, turning as it goes.
  const double xs[] = {1.8, 2.8, 3.8, 4.8, 5.6, 5.8, 5.0, 4.0, 3.0, 2.2};
  const double ys[] = {1.5, 1.0, 0.9, 1.3, 2.0, 3.0, 3.8, 4.1, 3.7, 3.0};
  for (int i = 0; i < 10; ++i) {
    truth.push_back(PlanarPose(xs[i], ys[i], -0.3 + 0.55 * i));
  }
  for (RegistrationMethod method : {RegistrationMethod::kNdt, RegistrationMethod::kPointToPlaneIcp,
                                    RegistrationMethod::kGicp}) {
    ScanRegistrarOptions options = Lms200Options();
    options.method = method;
    const RunFigures f = RunSynthetic(options, testing::Lms200Stop(), truth, Extrinsic());
    std::printf(
        "synthetic LMS200 10 stops, %s: ATE %.4f m (odometry %.4f m), rot %.3f deg "
        "(odometry %.3f), %d unregistered, %.1f ms/scan\n",
        RegistrationMethodName(method), f.registered.ate_rmse_m, f.odometry.ate_rmse_m,
        f.registered.rotation_rmse_deg, f.odometry.rotation_rmse_deg, f.unregistered,
        f.mean_total_ms);
    EXPECT_LE(f.registered.ate_rmse_m, 0.02) << RegistrationMethodName(method);
    EXPECT_LE(f.registered.ate_rmse_m, f.odometry.ate_rmse_m / 5) << RegistrationMethodName(method);
    EXPECT_EQ(f.unregistered, 0);
  }
}

// The submap's k-nearest pass runs on `threads` threads, each writing only its own points:
// the poses must not depend on the thread count. ICP takes the path that also fits the target
// normals over the kept neighbours (the second parallel pass).
TEST(SyntheticRunTest, ThreadCountDoesNotChangeTheResult) {
  std::vector<core::Pose> truth;
  for (int i = 0; i < 6; ++i) truth.push_back(PlanarPose(1.8 + 0.8 * i, 1.5 + 0.3 * i, 0.4 * i));
  for (RegistrationMethod method :
       {RegistrationMethod::kNdt, RegistrationMethod::kPointToPlaneIcp}) {
    ScanRegistrarOptions one = Lms200Options();
    one.method = method;
    one.threads = 1;
    ScanRegistrarOptions three = one;
    three.threads = 3;
    const RunFigures a = RunSynthetic(one, testing::Lms200Stop(), truth, Extrinsic());
    const RunFigures b = RunSynthetic(three, testing::Lms200Stop(), truth, Extrinsic());
    EXPECT_LE(a.registered.ate_rmse_m, 0.02) << RegistrationMethodName(method);
    EXPECT_EQ(a.unregistered, b.unregistered);
    ASSERT_EQ(a.estimate.size(), b.estimate.size());
    for (size_t i = 0; i < a.estimate.size(); ++i) {
      EXPECT_LE((a.estimate[i].translation - b.estimate[i].translation).norm(), 1e-4)
          << RegistrationMethodName(method) << " " << i;
      EXPECT_LE(RotationAngleRad(a.estimate[i].rotation, b.estimate[i].rotation), 1e-4)
          << RegistrationMethodName(method) << " " << i;
    }
  }
}

// 150 frames at 30 Hz: 0.3 m/s forward while panning ±30°; the camera 0.8 m up, pitched 0.15 rad.
std::vector<core::Pose> SweepTruth() {
  std::vector<core::Pose> truth;
  for (int i = 0; i < 150; ++i) {
    const double t = i / 30.0;
    truth.push_back(PlanarPose(1.5 + 0.3 * t, 2.0 + 0.1 * t, 0.5 * std::sin(0.8 * t)));
  }
  return truth;
}

core::Pose SweepExtrinsic() {
  core::Pose extrinsic;
  extrinsic.translation = {0.2, 0.0, 0.8};
  extrinsic.rotation = Eigen::Quaterniond(Eigen::AngleAxisd(0.15, Eigen::Vector3d::UnitY()));
  return extrinsic;
}

TEST(SyntheticRunTest, Sr4000FramesAlongASweep) {
  const std::vector<core::Pose> truth = SweepTruth();
  const core::Pose extrinsic = SweepExtrinsic();
  const RunFigures f = RunSynthetic(Sr4000Options(), testing::Sr4000Frame(), truth, extrinsic);
  std::printf(
      "synthetic SR4000 150 frames, ndt: ATE %.4f m (odometry %.4f m), rot %.3f deg "
      "(odometry %.3f), %d unregistered, %.1f ms/frame\n",
      f.registered.ate_rmse_m, f.odometry.ate_rmse_m, f.registered.rotation_rmse_deg,
      f.odometry.rotation_rmse_deg, f.unregistered, f.mean_total_ms);
  std::printf("  stages: pre %.1f submap %.1f reg %.1f insert %.1f ms\n", f.mean_ms.preprocess,
              f.mean_ms.submap, f.mean_ms.registration, f.mean_ms.insert);
  EXPECT_LE(f.registered.ate_rmse_m, 0.03);
  EXPECT_LE(f.unregistered, 5);
}

// The view-cone submap keeps what the camera can see until the next rebuild: registering the
// panning sweep with it must give the same poses as with the whole sphere of the submap. A cone
// about the wrong axis (or too narrow for the pan between rebuilds) would leave frames without
// their map and move or unregister them.
TEST(SyntheticRunTest, ViewConeSubmapRegistersLikeTheWholeSphere) {
  const std::vector<core::Pose> truth = SweepTruth();
  const core::Pose extrinsic = SweepExtrinsic();
  ScanRegistrarOptions sphere = Sr4000Options();
  sphere.submap_view_cone = false;
  ScanRegistrarOptions cone = Sr4000Options();
  ASSERT_TRUE(cone.submap_view_cone);  // the default
  const RunFigures a = RunSynthetic(sphere, testing::Sr4000Frame(), truth, extrinsic);
  const RunFigures b = RunSynthetic(cone, testing::Sr4000Frame(), truth, extrinsic);
  std::printf("view cone: ATE %.4f m (sphere %.4f m), %.1f vs %.1f ms submap per frame\n",
              b.registered.ate_rmse_m, a.registered.ate_rmse_m, b.mean_ms.submap, a.mean_ms.submap);
  EXPECT_LE(b.registered.ate_rmse_m, 0.03);
  EXPECT_EQ(b.unregistered, a.unregistered);
  ASSERT_EQ(a.estimate.size(), b.estimate.size());
  for (size_t i = 0; i < a.estimate.size(); ++i) {
    EXPECT_LE((a.estimate[i].translation - b.estimate[i].translation).norm(), 0.01) << i;
    EXPECT_LE(RotationAngleRad(a.estimate[i].rotation, b.estimate[i].rotation), 0.0035) << i;
  }
}

// The fleet mask (ScanRegistrarOptions::other_robot_radius_m) on planar laser scans of a 10 × 10 m
// room: robot "a" drives along y = 0 at `speed` m/s from x = -4, a scan every 0.1 s; then robot
// "b", at (x, -3), scans "a"'s body (20 returns 0.25 m in front of where it is at b's stamp,
// towards b). How many of b's returns are left out as on another robot.
size_t OtherRobotReturns(const ScanRegistrarOptions& options, double speed, int a_scans,
                         double b_stamp_s, double body_x) {
  const auto room_scan = [](double x, double y) {
    core::PointCloud cloud;
    for (int i = 0; i < 720; ++i) {
      const double angle = i * 2.0 * M_PI / 720.0;
      const double c = std::cos(angle), s = std::sin(angle);
      double t = 1e9;
      if (std::abs(c) > 1e-9) t = std::min(t, ((c > 0 ? 5.0 : -5.0) - x) / c);
      if (std::abs(s) > 1e-9) t = std::min(t, ((s > 0 ? 5.0 : -5.0) - y) / s);
      cloud.points.emplace_back(static_cast<float>(t * c), static_cast<float>(t * s), 0.0f);
    }
    return cloud;
  };
  auto registrar = ScanRegistrar::Create(options);
  EXPECT_TRUE(registrar.ok()) << registrar.status();
  if (!registrar.ok()) return 0;
  const auto stamp = [](double s) { return static_cast<int64_t>(std::llround(s * 1e9)) + 1; };
  for (int i = 0; i < a_scans; ++i) {
    const double x = -4.0 + speed * 0.1 * i;
    auto r =
        (*registrar)
            ->AddPlanarLaserScan(room_scan(x, 0.0), PlanarPose(x, 0.0, 0.0), core::Pose::Identity(),
                                 {"a", false, false, 0, stamp(0.1 * i)});
    EXPECT_TRUE(r.ok() && r->status == ScanStatus::kRegistered) << "a's scan " << i;
  }
  const double bx = body_x;
  core::PointCloud scan = room_scan(bx, -3.0);
  for (int k = 0; k < 20; ++k) {
    scan.points.emplace_back(static_cast<float>(-0.25 + 0.025 * k), 2.75f, 0.0f);  // a's body
  }
  auto r = (*registrar)
               ->AddPlanarLaserScan(scan, PlanarPose(bx, -3.0, 0.0), core::Pose::Identity(),
                                    {"b", false, false, 0, stamp(b_stamp_s)});
  EXPECT_TRUE(r.ok()) << r.status();
  return r.ok() ? r->other_robot_points : 0;
}

TEST(FleetMaskTest, AnotherRobotsBodyIsLeftOutWhereItWasAtTheScansStamp) {
  const ScanRegistrarOptions options = Sr4000Options();
  // Between two of a's poses (a at x = -3 at 2.0 s).
  EXPECT_EQ(OtherRobotReturns(options, 0.5, 60, 2.0, -3.0), 20u);
  // b's scan 1.5 s after a's newest pose (5.9 s, x = -1.05): a is 0.75 m further on.
  EXPECT_EQ(OtherRobotReturns(options, 0.5, 60, 7.4, -0.3), 20u);
  ScanRegistrarOptions not_lag_aware = options;
  not_lag_aware.other_robot_max_lag_s = 0.0;
  EXPECT_EQ(OtherRobotReturns(not_lag_aware, 0.5, 60, 7.4, -0.3), 0u)
      << "the case needs the lag to be followed";
  // A scan taken 55 s before a's newest pose (a held session's, registered once localised): a
  // at x = -3.5 at 5 s. Before, only the last 256 poses were kept (25 s of a laser alone).
  EXPECT_EQ(OtherRobotReturns(options, 0.1, 600, 5.0, -3.5), 20u);
  // No robot there at that time: nothing left out.
  EXPECT_EQ(OtherRobotReturns(options, 0.1, 600, 5.0, 2.0), 0u);
}

}  // namespace
}  // namespace hybridmap::mapping
