#include "io/scan_io.h"

#include <cmath>
#include <filesystem>
#include <fstream>
#include <random>
#include <string>

#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace hybridmap::io {
namespace {

namespace fs = std::filesystem;
using ::testing::HasSubstr;

class ScanIoTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ =
        fs::temp_directory_path() /
        ("hybridmap_io_test_" + std::to_string(::testing::UnitTest::GetInstance()->random_seed()) +
         "_" + ::testing::UnitTest::GetInstance()->current_test_info()->name());
    fs::remove_all(dir_);
    fs::create_directories(dir_);
  }
  void TearDown() override { fs::remove_all(dir_); }

  std::string Path(const std::string& name) const { return (dir_ / name).string(); }
  void WriteText(const std::string& name, const std::string& text) const {
    std::ofstream(Path(name)) << text;
  }

  fs::path dir_;
};

core::PointCloud RandomCloud(size_t n, bool with_intensity) {
  std::mt19937 rng(42);
  std::uniform_real_distribution<float> coord(-5.0f, 5.0f);
  core::PointCloud cloud;
  for (size_t i = 0; i < n; ++i) {
    cloud.points.emplace_back(coord(rng), coord(rng), coord(rng));
    if (with_intensity) cloud.intensity.push_back(static_cast<float>(i % 100) / 100.0f);
  }
  return cloud;
}

void ExpectSameCloud(const core::PointCloud& a, const core::PointCloud& b) {
  ASSERT_EQ(a.size(), b.size());
  ASSERT_EQ(a.intensity.size(), b.intensity.size());
  for (size_t i = 0; i < a.size(); ++i) {
    EXPECT_EQ(a.points[i], b.points[i]) << "point " << i;
    if (a.has_intensity()) {
      EXPECT_EQ(a.intensity[i], b.intensity[i]) << "point " << i;
    }
  }
}

TEST_F(ScanIoTest, ScanRoundTripsExactly) {
  for (const std::string ext : {".pcd", ".ply", ".PCD"}) {
    for (bool intensity : {false, true}) {
      SCOPED_TRACE(ext + (intensity ? " with intensity" : " without intensity"));
      const core::PointCloud cloud = RandomCloud(1000, intensity);
      const std::string path = Path(std::string("scan") + (intensity ? "_i" : "") + ext);
      ASSERT_TRUE(WriteScanFile(path, cloud).ok());
      absl::StatusOr<core::PointCloud> read = ReadScanFile(path);
      ASSERT_TRUE(read.ok()) << read.status();
      ExpectSameCloud(cloud, *read);
    }
  }
}

TEST_F(ScanIoTest, NonFinitePointsAreDropped) {
  WriteText("organised.pcd",
            "# .PCD v0.7\nVERSION 0.7\nFIELDS x y z intensity\nSIZE 4 4 4 4\nTYPE F F F F\n"
            "COUNT 1 1 1 1\nWIDTH 3\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS 3\nDATA ascii\n"
            "1 2 3 0.5\nnan nan nan 0\n4 5 6 0.25\n");
  absl::StatusOr<core::PointCloud> read = ReadScanFile(Path("organised.pcd"));
  ASSERT_TRUE(read.ok()) << read.status();
  ASSERT_EQ(read->size(), 2u);
  EXPECT_EQ(read->points[1], Eigen::Vector3f(4, 5, 6));
  EXPECT_EQ(read->intensity, (std::vector<float>{0.5f, 0.25f}));
}

TEST_F(ScanIoTest, DoubleFieldsAreConverted) {
  WriteText("double.pcd",
            "VERSION 0.7\nFIELDS x y z\nSIZE 8 8 8\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 1\nHEIGHT 1\n"
            "POINTS 1\nDATA ascii\n1.5 -2 3\n");
  absl::StatusOr<core::PointCloud> read = ReadScanFile(Path("double.pcd"));
  ASSERT_TRUE(read.ok()) << read.status();
  ASSERT_EQ(read->size(), 1u);
  EXPECT_EQ(read->points[0], Eigen::Vector3f(1.5f, -2.0f, 3.0f));
  EXPECT_FALSE(read->has_intensity());
}

TEST_F(ScanIoTest, ScanErrors) {
  EXPECT_EQ(ReadScanFile(Path("absent.pcd")).status().code(), absl::StatusCode::kNotFound);
  WriteText("garbage.ply", "this is not a ply file\n");
  EXPECT_EQ(ReadScanFile(Path("garbage.ply")).status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(ReadScanFile(Path("scan.xyz")).status().code(), absl::StatusCode::kInvalidArgument);
  // Empty files: PCL's readers crash on them, so they are refused before PCL sees them.
  for (const char* name : {"empty.pcd", "empty.ply"}) {
    WriteText(name, "");
    const absl::Status empty = ReadScanFile(Path(name)).status();
    EXPECT_EQ(empty.code(), absl::StatusCode::kInvalidArgument) << name;
    EXPECT_NE(empty.message().find("empty file (0 bytes)"), absl::string_view::npos) << empty;
  }
  core::PointCloud bad = RandomCloud(3, false);
  bad.intensity = {1.0f};
  EXPECT_EQ(WriteScanFile(Path("bad.pcd"), bad).code(), absl::StatusCode::kInvalidArgument);
}

// Files PCL's readers crash on (found by fuzz_pcd_scan / fuzz_ply_scan; the inputs are in
// fuzz/corpus/): INVALID_ARGUMENT naming the file, and this process goes on.
TEST_F(ScanIoTest, FilesThatCrashPclsReadersAreRefused) {
  // No VERSION line, and a TYPE line with types PCL does not know: PCDReader segfaults.
  WriteText("bad_type.pcd",
            "# .PCD v0.7\nVISROEN 0.7\nFIELDS x y z intensity\nSIZE 4 4 4 4\n"
            "TYPE F FT 0 0 0 R1 0 0 0\nPOINTS 3\nDATA ascii\n0 0 0 1\n1 0 0 2\n"
            "nan nan nan 0\n");
  // More vertices than the organised cloud's num_cols x num_rows: PLYReader fails an assert().
  WriteText("bad_size.ply",
            "ply\nformat ascii 1.0\nobj_info num_cols 1\nobj_info num_rows 1\n"
            "element vertex 2\nproperty float x\nproperty float y\nproperty float z\n"
            "end_header\n0 0 0\n1 1 1\n");
  for (const char* name : {"bad_type.pcd", "bad_size.ply"}) {
    const absl::Status status = ReadScanFile(Path(name)).status();
    EXPECT_EQ(status.code(), absl::StatusCode::kInvalidArgument) << name;
    EXPECT_THAT(status.message(), HasSubstr(Path(name))) << status;
  }
  EXPECT_THAT(ReadScanFile(Path("bad_type.pcd")).status().message(),
              HasSubstr("PCD reader crashed (signal 11"));
  EXPECT_THAT(ReadScanFile(Path("bad_size.ply")).status().message(),
              HasSubstr("PLY reader crashed (signal 6"));
}

TEST_F(ScanIoTest, TumRoundTripsWithExactStamps) {
  std::vector<StampedPose> poses;
  const int64_t stamps[] = {0,
                            1,
                            1'305'031'102'175'304'000,
                            999'999'999,
                            1'000'000'000,
                            9'000'000'000'123'456'789,
                            -1'500'000'000};
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> u(-10, 10);
  for (int64_t stamp : stamps) {
    StampedPose p;
    p.stamp_ns = stamp;
    p.pose.translation = Eigen::Vector3d(u(rng), u(rng), u(rng));
    p.pose.rotation = Eigen::Quaterniond(u(rng), u(rng), u(rng), u(rng)).normalized();
    poses.push_back(p);
  }
  ASSERT_TRUE(WriteTumFile(Path("poses.txt"), poses).ok());
  absl::StatusOr<std::vector<StampedPose>> read = ReadTumFile(Path("poses.txt"));
  ASSERT_TRUE(read.ok()) << read.status();
  ASSERT_EQ(read->size(), poses.size());
  for (size_t i = 0; i < poses.size(); ++i) {
    EXPECT_EQ((*read)[i].stamp_ns, poses[i].stamp_ns);
    EXPECT_EQ((*read)[i].pose.translation, poses[i].pose.translation);
    EXPECT_NEAR((*read)[i].pose.rotation.angularDistance(poses[i].pose.rotation), 0.0, 1e-12);
  }
  EXPECT_EQ(FormatTumLine(StampedPose{1'000'000'001, core::Pose::Identity()}),
            "1.000000001 0 0 0 0 0 0 1");
}

TEST_F(ScanIoTest, TumStampsAreParsedWithoutDoubles) {
  WriteText("poses.txt",
            "# comment\n\n1305031102.175304 0 0 0 0 0 0 1\n"
            "  1305031102.1753040000\t1 2 3 0 0 0 1  \r\n"
            "0.000000001 0 0 0 0 0 0 1\n"
            "42 0 0 0 0 0 0 1\n"
            "9007199254.740993001 0 0 0 0 0 0 1\n");
  absl::StatusOr<std::vector<StampedPose>> read = ReadTumFile(Path("poses.txt"));
  ASSERT_TRUE(read.ok()) << read.status();
  ASSERT_EQ(read->size(), 5u);
  EXPECT_EQ((*read)[0].stamp_ns, 1'305'031'102'175'304'000);
  EXPECT_EQ((*read)[1].stamp_ns, 1'305'031'102'175'304'000);
  EXPECT_EQ((*read)[1].pose.translation, Eigen::Vector3d(1, 2, 3));
  EXPECT_EQ((*read)[2].stamp_ns, 1);
  EXPECT_EQ((*read)[3].stamp_ns, 42'000'000'000);
  EXPECT_EQ((*read)[4].stamp_ns, 9'007'199'254'740'993'001);
}

TEST_F(ScanIoTest, MalformedTumLinesAreRejectedWithLineNumbers) {
  const std::string good = "1.0 0 0 0 0 0 0 1\n";
  const std::pair<std::string, std::string> cases[] = {
      {"1.0 0 0 0 0 0 1\n", "expected 8 values"},
      {"1.0 0 0 0 0 0 0 1 5\n", "expected 8 values"},
      {"1e3 0 0 0 0 0 0 1\n", "not a decimal"},
      {"abc 0 0 0 0 0 0 1\n", "not a decimal"},
      {"1.0000000001 0 0 0 0 0 0 1\n", "nanosecond"},
      {"99999999999 0 0 0 0 0 0 1\n", "out of range"},
      {"1.0 x 0 0 0 0 0 1\n", "not a number"},
      {"1.0 nan 0 0 0 0 0 1\n", ""},
      {"1.0 0 0 inf 0 0 0 1\n", ""},
      {"1.0 0 0 0 0 0 0 2\n", ""},
      {"1.0 0 0 0 nan 0 0 1\n", ""},
  };
  for (const auto& [line, message] : cases) {
    SCOPED_TRACE(line);
    WriteText("bad.txt", "# header\n" + good + line + good);
    absl::StatusOr<std::vector<StampedPose>> read = ReadTumFile(Path("bad.txt"));
    ASSERT_FALSE(read.ok());
    EXPECT_EQ(read.status().code(), absl::StatusCode::kInvalidArgument);
    EXPECT_THAT(read.status().message(), HasSubstr(Path("bad.txt") + ":3: "));
    EXPECT_THAT(read.status().message(), HasSubstr(message));
  }
  EXPECT_EQ(ReadTumFile(Path("absent.txt")).status().code(), absl::StatusCode::kNotFound);
}

TEST_F(ScanIoTest, NanPoseIsRefused) {
  WriteText("nan.txt", "1 nan nan nan 0 0 0 1\n");
  EXPECT_FALSE(ReadTumFile(Path("nan.txt")).ok());
  WriteText("extrinsic.txt", "0 0 nan 0 0 0 1\n");
  absl::StatusOr<core::Pose> extrinsic = ReadExtrinsicFile(Path("extrinsic.txt"));
  ASSERT_FALSE(extrinsic.ok());
  EXPECT_THAT(extrinsic.status().message(), HasSubstr("extrinsic.txt:1: "));
}

TEST_F(ScanIoTest, ExtrinsicRoundTripsAndAbsentIsIdentity) {
  absl::StatusOr<core::Pose> absent = ReadExtrinsicFile(Path("extrinsic.txt"));
  ASSERT_TRUE(absent.ok());
  EXPECT_EQ(absent->translation, Eigen::Vector3d::Zero());
  EXPECT_EQ(absent->rotation.coeffs(), Eigen::Quaterniond::Identity().coeffs());

  core::Pose extrinsic;
  extrinsic.translation = Eigen::Vector3d(0.1, -0.02, 0.45);
  extrinsic.rotation = Eigen::Quaterniond(Eigen::AngleAxisd(0.3, Eigen::Vector3d::UnitY()));
  ASSERT_TRUE(WriteExtrinsicFile(Path("extrinsic.txt"), extrinsic).ok());
  absl::StatusOr<core::Pose> read = ReadExtrinsicFile(Path("extrinsic.txt"));
  ASSERT_TRUE(read.ok()) << read.status();
  EXPECT_EQ(read->translation, extrinsic.translation);
  EXPECT_NEAR(read->rotation.angularDistance(extrinsic.rotation), 0.0, 1e-12);

  WriteText("two.txt", "0 0 0 0 0 0 1\n0 0 0 0 0 0 1\n");
  EXPECT_THAT(ReadExtrinsicFile(Path("two.txt")).status().message(), HasSubstr("two.txt:2: "));
  WriteText("empty.txt", "# nothing\n");
  EXPECT_FALSE(ReadExtrinsicFile(Path("empty.txt")).ok());
}

TEST_F(ScanIoTest, ListScanFilesSortsByName) {
  const core::PointCloud cloud = RandomCloud(10, false);
  for (const std::string name : {"0003.pcd", "0001.PLY", "0002.pcd"}) {
    ASSERT_TRUE(WriteScanFile(Path(name), cloud).ok());
  }
  WriteText("poses.txt", "");
  fs::create_directories(dir_ / "sub.pcd");
  absl::StatusOr<std::vector<std::string>> files = ListScanFiles(dir_.string());
  ASSERT_TRUE(files.ok()) << files.status();
  EXPECT_EQ(*files,
            (std::vector<std::string>{Path("0001.PLY"), Path("0002.pcd"), Path("0003.pcd")}));
  EXPECT_EQ(ListScanFiles(Path("absent")).status().code(), absl::StatusCode::kNotFound);
  EXPECT_EQ(ListScanFiles(Path("poses.txt")).status().code(), absl::StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace hybridmap::io
