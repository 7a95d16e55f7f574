#include "service/scan_intake.h"

#include <gtest/gtest.h>
#include <zlib.h>

#include <cmath>
#include <limits>
#include <random>

#include "absl/strings/str_cat.h"
#include "core/draco_codec.h"

namespace hybridmap::service {
namespace {

core::PointCloud Cloud(size_t n) {
  std::mt19937 rng(11);
  std::uniform_real_distribution<float> d(-5.0f, 5.0f);
  core::PointCloud c;
  for (size_t i = 0; i < n; ++i) c.points.emplace_back(d(rng), d(rng), d(rng));
  return c;
}

uint32_t Crc(const std::string& s) {
  return static_cast<uint32_t>(
      crc32(crc32(0L, Z_NULL, 0), reinterpret_cast<const Bytef*>(s.data()), s.size()));
}

v1::ScanUpload MakeUpload(const core::EncodedCloud& enc, uint64_t seq = 1) {
  v1::ScanUpload m;
  v1::ScanHeader* h = m.mutable_header();
  h->set_map_id("lab");
  h->set_robot_id("r1");
  h->set_session_id("r1.run-1");
  h->set_seq(seq);
  h->set_stamp_ns(1'000'000'000);
  h->mutable_odom_pose()->mutable_rotation()->set_w(1.0);
  h->set_sensor_kind(v1::SENSOR_KIND_TOF_CAMERA);
  h->mutable_encoding()->set_codec(enc.codec);
  h->mutable_encoding()->set_codec_version(enc.codec_version);
  h->mutable_encoding()->set_point_count(enc.point_count);
  h->mutable_encoding()->set_quantization_bits(static_cast<uint32_t>(enc.quantization_bits));
  h->set_payload_bytes(enc.bytes.size());
  h->set_payload_crc32(Crc(enc.bytes));
  m.set_chunk_index(0);
  m.set_chunk_count(1);
  m.set_data(enc.bytes);
  return m;
}

class ScanIntakeTest : public ::testing::Test {
 protected:
  void SetUp() override {
    auto enc = core::EncodeDraco(Cloud(2000), core::DracoEncodeOptions{});
    ASSERT_TRUE(enc.ok());
    encoded_ = *enc;
  }
  absl::Status Feed(v1::ScanUpload m) {
    ScanAssembler assembler(limits_);
    auto r = assembler.Add(m);
    if (!r.ok()) return r.status();
    if (!r->has_value()) return absl::InternalError("incomplete");
    return ValidateScan(std::move(**r), limits_).status();
  }
  engine::IngestLimits limits_;
  core::EncodedCloud encoded_;
};

TEST_F(ScanIntakeTest, AcceptsValidSingleChunkScan) {
  ScanAssembler assembler(limits_);
  v1::ScanUpload m = MakeUpload(encoded_);
  auto r = assembler.Add(m);
  ASSERT_TRUE(r.ok()) << r.status();
  ASSERT_TRUE(r->has_value());
  auto record = ValidateScan(std::move(**r), limits_);
  ASSERT_TRUE(record.ok()) << record.status();
  EXPECT_EQ(record->record.payload, encoded_.bytes);
  EXPECT_EQ(record->record.point_count, 2000u);
  EXPECT_EQ(record->record.seq, 1u);
  EXPECT_EQ(record->cloud.size(), 2000u);
}

// Kind 5 (a planar laser, registered in the plane) is accepted; a value the API does not know
// is refused with a message naming the field.
TEST_F(ScanIntakeTest, SensorKindPlanarLaserIsAcceptedAndUnknownKindsAreNot) {
  v1::ScanUpload m = MakeUpload(encoded_);
  m.mutable_header()->set_sensor_kind(v1::SENSOR_KIND_LIDAR_2D_PLANAR);
  EXPECT_TRUE(Feed(m).ok());
  m.mutable_header()->set_sensor_kind(static_cast<v1::SensorKind>(6));
  const absl::Status status = Feed(m);
  EXPECT_EQ(status.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(status.message().find("header.sensor_kind 6 is not a known SensorKind"),
            std::string::npos)
      << status;
}

TEST_F(ScanIntakeTest, ReassemblesChunks) {
  v1::ScanUpload full = MakeUpload(encoded_);
  const std::string bytes = full.data();
  const size_t piece = bytes.size() / 3 + 1;
  ScanAssembler assembler(limits_);
  for (uint32_t i = 0; i < 3; ++i) {
    v1::ScanUpload m;
    if (i == 0) *m.mutable_header() = full.header();
    m.set_chunk_index(i);
    m.set_chunk_count(3);
    m.set_data(bytes.substr(i * piece, piece));
    auto r = assembler.Add(m);
    ASSERT_TRUE(r.ok()) << r.status();
    EXPECT_EQ(r->has_value(), i == 2);
    if (i == 2) {
      EXPECT_EQ((*r)->payload, bytes);
    }
  }
}

// A scan's payload_bytes are held from its first chunk until its last, an error, or the end of
// its assembler; a scan that does not fit beside what others hold is refused at its first chunk.
TEST_F(ScanIntakeTest, PartlyReceivedScansStayWithinTheirBudget) {
  v1::ScanUpload full = MakeUpload(encoded_);
  const size_t bytes = full.data().size();
  PartialScanBudget budget(bytes * 3 / 2);  // room for one scan, not two
  v1::ScanUpload first;
  *first.mutable_header() = full.header();
  first.set_chunk_index(0);
  first.set_chunk_count(2);
  first.set_data(full.data().substr(0, bytes / 2));
  {
    ScanAssembler stalled(limits_, &budget);
    v1::ScanUpload m = first;
    ASSERT_TRUE(stalled.Add(m).ok());
    EXPECT_EQ(budget.held(), bytes);
    ScanAssembler other(limits_, &budget);
    m = MakeUpload(encoded_, 2);
    auto refused = other.Add(m);
    ASSERT_EQ(refused.status().code(), absl::StatusCode::kResourceExhausted);
    EXPECT_TRUE(other.refused_by_budget());
    EXPECT_EQ(refused.status().message(),
              absl::StrCat("scan seq 2 of session \"r1.run-1\": the scans partly received on all "
                           "streams fill the server's ",
                           bytes * 3 / 2, " bytes for them (max_partial_scan_bytes): no room for ",
                           "this scan's ", bytes, " bytes now; retry in 1000 ms"));
    EXPECT_EQ(budget.held(), bytes);
  }
  EXPECT_EQ(budget.held(), 0u);  // the stalled assembler went: its room is back
  ScanAssembler assembler(limits_, &budget);
  v1::ScanUpload m = first;
  ASSERT_TRUE(assembler.Add(m).ok());
  m.clear_header();
  m.set_chunk_index(1);
  m.set_data(full.data().substr(bytes / 2));
  auto done = assembler.Add(m);
  ASSERT_TRUE(done.ok()) << done.status();
  ASSERT_TRUE(done->has_value());
  EXPECT_FALSE(assembler.refused_by_budget());
  EXPECT_EQ(budget.held(), 0u);  // complete: given back
  m = first;
  ASSERT_TRUE(assembler.Add(m).ok());
  m = first;  // chunk 0 again: refused, and the room is given back
  EXPECT_FALSE(assembler.Add(m).ok());
  EXPECT_FALSE(assembler.refused_by_budget());
  EXPECT_EQ(budget.held(), 0u);
}

TEST_F(ScanIntakeTest, RefusesChunksThatDoNotAddUp) {
  v1::ScanUpload full = MakeUpload(encoded_);
  // Out of order.
  {
    ScanAssembler a(limits_);
    v1::ScanUpload m0 = full;
    m0.set_chunk_count(2);
    m0.set_data(full.data().substr(0, 10));
    ASSERT_TRUE(a.Add(m0).ok());
    v1::ScanUpload m2;
    m2.set_chunk_index(2);
    m2.set_chunk_count(2);
    m2.set_data("x");
    auto r = a.Add(m2);
    EXPECT_EQ(r.status().code(), absl::StatusCode::kInvalidArgument);
    EXPECT_NE(r.status().message().find("out of order"), std::string::npos);
    EXPECT_FALSE(a.in_progress());
  }
  // Fewer bytes than announced.
  {
    v1::ScanUpload m = full;
    m.set_data(full.data().substr(0, full.data().size() - 1));
    EXPECT_EQ(Feed(m).code(), absl::StatusCode::kInvalidArgument);
  }
  // Continuation without a scan in progress.
  {
    ScanAssembler a(limits_);
    v1::ScanUpload m;
    m.set_chunk_index(1);
    m.set_chunk_count(2);
    m.set_data("abc");
    EXPECT_EQ(a.Add(m).status().code(), absl::StatusCode::kInvalidArgument);
  }
  // Checksum mismatch.
  {
    v1::ScanUpload m = full;
    m.mutable_header()->set_payload_crc32(full.header().payload_crc32() ^ 1u);
    absl::Status s = Feed(m);
    EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument);
    EXPECT_NE(s.message().find("payload_crc32"), std::string::npos);
  }
}

TEST_F(ScanIntakeTest, RefusesBadHeadersNamingTheField) {
  const double nan = std::numeric_limits<double>::quiet_NaN();
  struct Case {
    const char* field;
    std::function<void(v1::ScanHeader*)> mutate;
    absl::StatusCode code;
  };
  const std::vector<Case> cases = {
      {"header.map_id", [](v1::ScanHeader* h) { h->set_map_id(""); },
       absl::StatusCode::kInvalidArgument},
      {"header.robot_id", [](v1::ScanHeader* h) { h->set_robot_id("a b"); },
       absl::StatusCode::kInvalidArgument},
      {"header.seq", [](v1::ScanHeader* h) { h->set_seq(0); }, absl::StatusCode::kInvalidArgument},
      {"header.odom_pose.translation",
       [nan](v1::ScanHeader* h) { h->mutable_odom_pose()->mutable_translation()->set_x(nan); },
       absl::StatusCode::kInvalidArgument},
      {"header.odom_pose.rotation",
       [](v1::ScanHeader* h) { h->mutable_odom_pose()->mutable_rotation()->set_w(1.5); },
       absl::StatusCode::kInvalidArgument},
      {"header.extrinsic.rotation",
       [](v1::ScanHeader* h) { h->mutable_extrinsic()->mutable_translation()->set_z(1.4); },
       absl::StatusCode::kInvalidArgument},  // rotation left all-zero: not unit
      {"header.encoding.codec", [](v1::ScanHeader* h) { h->mutable_encoding()->set_codec("zip"); },
       absl::StatusCode::kInvalidArgument},
      {"header.encoding.point_count",
       [](v1::ScanHeader* h) { h->mutable_encoding()->set_point_count(6'000'000); },
       absl::StatusCode::kResourceExhausted},
      {"header.encoding.point_count",
       [](v1::ScanHeader* h) { h->mutable_encoding()->set_point_count(1999); },
       absl::StatusCode::kInvalidArgument},
      {"header.encoding.codec_version",
       [](v1::ScanHeader* h) { h->mutable_encoding()->set_codec_version("9.9"); },
       absl::StatusCode::kInvalidArgument},
      {"header.payload_bytes", [](v1::ScanHeader* h) { h->set_payload_bytes(size_t{65} << 20); },
       absl::StatusCode::kResourceExhausted},
  };
  for (const Case& c : cases) {
    v1::ScanUpload m = MakeUpload(encoded_);
    c.mutate(m.mutable_header());
    const absl::Status s = Feed(m);
    EXPECT_EQ(s.code(), c.code) << c.field << ": " << s;
    EXPECT_NE(s.message().find(c.field), std::string::npos) << c.field << ": " << s;
  }
}

TEST_F(ScanIntakeTest, ErrorsNameTheScan) {
  // A header error (docs/api.md "Error codes": `scan seq 12 of session "r1.run": header...`).
  v1::ScanUpload bad = MakeUpload(encoded_, 12);
  bad.mutable_header()->mutable_odom_pose()->mutable_rotation()->set_w(1.2);
  const absl::Status header = Feed(bad);
  EXPECT_EQ(header.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(
      header.message().rfind("scan seq 12 of session \"r1.run-1\": header.odom_pose.rotation", 0),
      0u)
      << header.message();

  // A chunk error after chunk 0 names the scan chunk 0 began.
  ScanAssembler a(limits_);
  v1::ScanUpload m0 = MakeUpload(encoded_, 7);
  const std::string payload = m0.data();
  m0.set_chunk_count(2);
  m0.set_data(payload.substr(0, 10));
  ASSERT_TRUE(a.Add(m0).ok());
  v1::ScanUpload m2;
  m2.set_chunk_index(2);
  m2.set_chunk_count(2);
  m2.set_data("x");
  const absl::Status chunk = a.Add(m2).status();
  EXPECT_EQ(chunk.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(chunk.message().rfind("scan seq 7 of session \"r1.run-1\": ", 0), 0u)
      << chunk.message();
}

TEST_F(ScanIntakeTest, RefusesBadPayloads) {
  v1::ScanUpload m = MakeUpload(encoded_);
  std::string junk(500, 'x');
  m.set_data(junk);
  m.mutable_header()->set_payload_bytes(junk.size());
  m.mutable_header()->set_payload_crc32(Crc(junk));
  absl::Status s = Feed(m);
  EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(s.message().find("data:"), std::string::npos) << s;

  // Truncated Draco with a matching checksum.
  v1::ScanUpload t = MakeUpload(encoded_);
  const std::string cut = encoded_.bytes.substr(0, encoded_.bytes.size() / 2);
  t.set_data(cut);
  t.mutable_header()->set_payload_bytes(cut.size());
  t.mutable_header()->set_payload_crc32(Crc(cut));
  EXPECT_EQ(Feed(t).code(), absl::StatusCode::kInvalidArgument);
}

// A payload Draco's decoder asks 13.5 GB for (fuzz_draco_scan; core/draco_codec_test.cc has the
// decoder-level test): the scan is refused naming the data, and this process goes on.
TEST_F(ScanIntakeTest, APayloadThatExhaustsDracosDecoderIsRefused) {
  const std::string crafted(
      "\x44\x52\x41\x43\x4f\x02\x00\x00\x01\x00\x03\x02\x00\x00\x00\x01\x01\x00\x09\x03\x00\x00"
      "\x00\x00\x00\x00\x41\x43\x4f\x02\x00\x00\x01\x00\x03\x02\x00\x00\x00\x01\x01\x00\x09\x00"
      "\x00\x00\xd5\x13\x03\xed\x01\xff\xff\x01\x01\x01\xa6\xff\x00\x10\x01\x01\x01\x00",
      64);
  v1::ScanUpload m = MakeUpload(encoded_);
  m.set_data(crafted);
  m.mutable_header()->mutable_encoding()->set_codec_version("2.0");
  m.mutable_header()->mutable_encoding()->set_point_count(2);
  m.mutable_header()->set_payload_bytes(crafted.size());
  m.mutable_header()->set_payload_crc32(Crc(crafted));
  const absl::Status s = Feed(m);
  EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(s.message().find("data: Draco's decoder"), std::string::npos) << s;
}

}  // namespace
}  // namespace hybridmap::service
