#include "core/draco_codec.h"

#include <cmath>
#include <cstring>
#include <memory>

#include "absl/strings/str_cat.h"
#include "core/isolated_call.h"
#include "draco/compression/config/compression_shared.h"
#include "draco/compression/decode.h"
#include "draco/compression/encode.h"
#include "draco/point_cloud/point_cloud.h"
#include "draco/point_cloud/point_cloud_builder.h"

namespace hybridmap::core {
namespace {

// Draco header: "DRACO", major, minor, encoder type, encoder method, uint16 flags.
constexpr size_t kDracoHeaderBytes = 11;
// Point cloud geometry data starts with the int32 point count in bitstreams 2.x.
constexpr size_t kPointCountOffset = kDracoHeaderBytes;
constexpr uint16_t kMetadataFlagMask = 0x8000;
constexpr uint8_t kPointCloudGeometry = 0;  // draco::POINT_CLOUD

absl::Status FromDraco(const draco::Status& status, absl::string_view what) {
  if (status.ok()) return absl::OkStatus();
  return absl::InvalidArgumentError(absl::StrCat(what, ": ", status.error_msg_string()));
}

absl::Status CheckBits(int bits, absl::string_view name) {
  if (bits < 1 || bits > 30) {
    return absl::InvalidArgumentError(absl::StrCat(name, " must be within 1..30, got ", bits));
  }
  return absl::OkStatus();
}

}  // namespace

std::string DracoHeader::Version() const { return absl::StrCat(version_major, ".", version_minor); }

double DracoQuantizationBound(double largest_extent_m, int quantization_bits) {
  const double max_quantized = std::ldexp(1.0, quantization_bits) - 1.0;
  return 0.5 * largest_extent_m / max_quantized;
}

absl::StatusOr<DracoHeader> InspectDraco(absl::string_view bytes, const DracoDecodeLimits& limits) {
  if (bytes.empty()) return absl::InvalidArgumentError("payload is empty");
  if (bytes.size() > limits.max_bytes) {
    return absl::ResourceExhaustedError(
        absl::StrCat("payload has ", bytes.size(), " bytes, over the cap of ", limits.max_bytes));
  }
  if (bytes.size() < kPointCountOffset + 4) {
    return absl::InvalidArgumentError(
        absl::StrCat("payload of ", bytes.size(), " bytes is too short for a Draco point cloud"));
  }
  if (bytes.substr(0, 5) != "DRACO") {
    return absl::InvalidArgumentError("payload is not Draco data (no DRACO magic)");
  }
  const auto* u = reinterpret_cast<const uint8_t*>(bytes.data());
  DracoHeader header;
  header.version_major = u[5];
  header.version_minor = u[6];
  if (header.version_major != draco::kDracoPointCloudBitstreamVersionMajor ||
      header.version_minor > draco::kDracoPointCloudBitstreamVersionMinor) {
    return absl::InvalidArgumentError(
        absl::StrCat("unsupported Draco bitstream version ", header.Version(),
                     " (this build reads ", int{draco::kDracoPointCloudBitstreamVersionMajor},
                     ".0 to ", int{draco::kDracoPointCloudBitstreamVersionMajor}, ".",
                     int{draco::kDracoPointCloudBitstreamVersionMinor}, ")"));
  }
  if (u[7] != kPointCloudGeometry) {
    return absl::InvalidArgumentError(
        absl::StrCat("Draco payload holds geometry type ", int{u[7]}, ", expected a point cloud"));
  }
  if (u[8] != draco::POINT_CLOUD_SEQUENTIAL_ENCODING &&
      u[8] != draco::POINT_CLOUD_KD_TREE_ENCODING) {
    return absl::InvalidArgumentError(
        absl::StrCat("unknown Draco point cloud encoding method ", int{u[8]}));
  }
  header.sequential = u[8] == draco::POINT_CLOUD_SEQUENTIAL_ENCODING;
  const uint16_t flags = static_cast<uint16_t>(u[9] | (u[10] << 8));
  if (flags & kMetadataFlagMask) {
    return absl::InvalidArgumentError("Draco payloads with metadata are not accepted");
  }
  int32_t num_points = 0;
  std::memcpy(&num_points, bytes.data() + kPointCountOffset, sizeof(num_points));
  if (num_points <= 0) {
    return absl::InvalidArgumentError(
        absl::StrCat("Draco payload claims ", num_points, " points; expected at least 1"));
  }
  header.num_points = static_cast<uint32_t>(num_points);
  if (header.num_points > limits.max_points) {
    return absl::ResourceExhaustedError(absl::StrCat("payload claims ", header.num_points,
                                                     " points, over the cap of ", limits.max_points,
                                                     " points per scan"));
  }
  const uint64_t plausible = uint64_t{limits.max_points_per_byte} * bytes.size();
  if (header.num_points > plausible) {
    return absl::InvalidArgumentError(
        absl::StrCat("payload claims ", header.num_points, " points but its ", bytes.size(),
                     " bytes can hold at most ", plausible, " (truncated or corrupt)"));
  }
  return header;
}

absl::StatusOr<EncodedCloud> EncodeDraco(const PointCloud& cloud,
                                         const DracoEncodeOptions& options) {
  if (cloud.empty()) return absl::InvalidArgumentError("cannot encode an empty point cloud");
  if (cloud.has_intensity() && cloud.intensity.size() != cloud.size()) {
    return absl::InvalidArgumentError(absl::StrCat("cloud has ", cloud.size(), " points but ",
                                                   cloud.intensity.size(), " intensities"));
  }
  if (cloud.size() > static_cast<size_t>(INT32_MAX)) {
    return absl::InvalidArgumentError("cloud has too many points for Draco");
  }
  if (absl::Status s = CheckBits(options.quantization_bits, "quantization_bits"); !s.ok()) return s;
  if (cloud.has_intensity()) {
    if (absl::Status s = CheckBits(options.intensity_quantization_bits, "intensity bits"); !s.ok())
      return s;
  }
  if (options.compression_level < 0 || options.compression_level > 10) {
    return absl::InvalidArgumentError(
        absl::StrCat("compression_level must be within 0..10, got ", options.compression_level));
  }
  for (size_t i = 0; i < cloud.size(); ++i) {
    if (!cloud.points[i].allFinite()) {
      return absl::InvalidArgumentError(absl::StrCat("point ", i, " is not finite"));
    }
    if (cloud.has_intensity() && !std::isfinite(cloud.intensity[i])) {
      return absl::InvalidArgumentError(absl::StrCat("intensity of point ", i, " is not finite"));
    }
  }

  const auto n = static_cast<draco::PointIndex::ValueType>(cloud.size());
  draco::PointCloudBuilder builder;
  builder.Start(n);
  const int pos_att =
      builder.AddAttribute(draco::GeometryAttribute::POSITION, 3, draco::DT_FLOAT32);
  builder.SetAttributeValuesForAllPoints(pos_att, cloud.points.data(), sizeof(Eigen::Vector3f));
  if (cloud.has_intensity()) {
    const int int_att =
        builder.AddAttribute(draco::GeometryAttribute::GENERIC, 1, draco::DT_FLOAT32);
    builder.SetAttributeValuesForAllPoints(int_att, cloud.intensity.data(), sizeof(float));
  }
  std::unique_ptr<draco::PointCloud> pc = builder.Finalize(/*deduplicate_points=*/false);
  if (!pc) return absl::InternalError("Draco point cloud builder failed");

  draco::Encoder encoder;
  encoder.SetAttributeQuantization(draco::GeometryAttribute::POSITION, options.quantization_bits);
  if (cloud.has_intensity()) {
    encoder.SetAttributeQuantization(draco::GeometryAttribute::GENERIC,
                                     options.intensity_quantization_bits);
  }
  const int speed = 10 - options.compression_level;
  encoder.SetSpeedOptions(speed, speed);
  encoder.SetEncodingMethod(options.preserve_order ? draco::POINT_CLOUD_SEQUENTIAL_ENCODING
                                                   : draco::POINT_CLOUD_KD_TREE_ENCODING);
  draco::EncoderBuffer buffer;
  if (absl::Status s = FromDraco(encoder.EncodePointCloudToBuffer(*pc, &buffer), "Draco encode");
      !s.ok()) {
    return s;
  }
  EncodedCloud out;
  out.bytes.assign(buffer.data(), buffer.size());
  out.codec_version = absl::StrCat(int{draco::kDracoPointCloudBitstreamVersionMajor}, ".",
                                   int{draco::kDracoPointCloudBitstreamVersionMinor});
  out.point_count = static_cast<uint32_t>(cloud.size());
  out.quantization_bits = options.quantization_bits;
  out.has_intensity = cloud.has_intensity();
  return out;
}

absl::StatusOr<PointCloud> DecodeDraco(absl::string_view bytes, const DracoDecodeLimits& limits) {
  absl::StatusOr<DracoHeader> header = InspectDraco(bytes, limits);
  if (!header.ok()) return header.status();

  draco::DecoderBuffer buffer;
  buffer.Init(bytes.data(), bytes.size());
  draco::Decoder decoder;
  auto decoded = decoder.DecodePointCloudFromBuffer(&buffer);
  if (!decoded.ok()) {
    return absl::InvalidArgumentError(
        absl::StrCat("Draco decode failed: ", decoded.status().error_msg_string()));
  }
  const std::unique_ptr<draco::PointCloud> pc = std::move(decoded).value();
  if (pc->num_points() != header->num_points) {
    return absl::InvalidArgumentError(absl::StrCat("Draco payload decoded to ", pc->num_points(),
                                                   " points, its header claims ",
                                                   header->num_points));
  }
  const draco::PointAttribute* pos = pc->GetNamedAttribute(draco::GeometryAttribute::POSITION);
  if (pos == nullptr || pos->num_components() != 3 || pos->data_type() != draco::DT_FLOAT32) {
    return absl::InvalidArgumentError("Draco payload has no float32 xyz POSITION attribute");
  }
  const int generic_count = pc->NumNamedAttributes(draco::GeometryAttribute::GENERIC);
  const draco::PointAttribute* intensity = nullptr;
  if (generic_count == 1) {
    intensity = pc->GetNamedAttribute(draco::GeometryAttribute::GENERIC);
    if (intensity->num_components() != 1 || intensity->data_type() != draco::DT_FLOAT32) {
      return absl::InvalidArgumentError("Draco intensity attribute must be one float32 per point");
    }
  }
  const int expected_attributes = 1 + (intensity != nullptr ? 1 : 0);
  if (pc->num_attributes() != expected_attributes || generic_count > 1) {
    return absl::InvalidArgumentError(
        absl::StrCat("Draco payload has ", pc->num_attributes(),
                     " attributes; accepted are POSITION and at most one intensity"));
  }

  PointCloud cloud;
  cloud.points.resize(pc->num_points());
  if (intensity != nullptr) cloud.intensity.resize(pc->num_points());
  for (draco::PointIndex i(0); i < pc->num_points(); ++i) {
    Eigen::Vector3f& p = cloud.points[i.value()];
    pos->GetValue(pos->mapped_index(i), p.data());
    if (!p.allFinite()) {
      return absl::InvalidArgumentError(
          absl::StrCat("decoded point ", i.value(), " is not finite"));
    }
    if (intensity != nullptr) {
      intensity->GetValue(intensity->mapped_index(i), &cloud.intensity[i.value()]);
    }
  }
  return cloud;
}

namespace {

// DecodeDraco's answer as the child sends it: 'E', the status code (int32) and its message; or
// 'C', the point count (uint64), whether intensity follows (uint8), the points, the intensities.
// Parent and child are the same binary, so values go as their bytes in memory.
std::string SerializeDecoded(const absl::StatusOr<PointCloud>& cloud) {
  std::string out;
  auto put = [&out](const void* data, size_t size) {
    out.append(static_cast<const char*>(data), size);
  };
  if (!cloud.ok()) {
    const int32_t code = static_cast<int32_t>(cloud.status().code());
    out.push_back('E');
    put(&code, sizeof(code));
    out.append(cloud.status().message().data(), cloud.status().message().size());
    return out;
  }
  const uint64_t n = cloud->size();
  const uint8_t has_intensity = cloud->has_intensity() ? 1 : 0;
  out.push_back('C');
  put(&n, sizeof(n));
  put(&has_intensity, sizeof(has_intensity));
  put(cloud->points.data(), n * sizeof(Eigen::Vector3f));
  if (has_intensity) put(cloud->intensity.data(), n * sizeof(float));
  return out;
}

absl::StatusOr<PointCloud> ParseDecoded(absl::string_view in) {
  const absl::Status malformed = absl::InternalError("Draco's decoder sent a malformed answer");
  if (in.empty()) return malformed;
  const char kind = in.front();
  in.remove_prefix(1);
  if (kind == 'E' && in.size() >= sizeof(int32_t)) {
    int32_t code = 0;
    std::memcpy(&code, in.data(), sizeof(code));
    return absl::Status(static_cast<absl::StatusCode>(code), in.substr(sizeof(code)));
  }
  uint64_t n = 0;
  if (kind != 'C' || in.size() < sizeof(n) + 1) return malformed;
  std::memcpy(&n, in.data(), sizeof(n));
  const bool has_intensity = in[sizeof(n)] != 0;
  in.remove_prefix(sizeof(n) + 1);
  const size_t per_point = sizeof(Eigen::Vector3f) + (has_intensity ? sizeof(float) : 0);
  if (n > in.size() / per_point || in.size() != n * per_point) return malformed;
  PointCloud cloud;
  cloud.points.resize(n);
  std::memcpy(static_cast<void*>(cloud.points.data()), in.data(), n * sizeof(Eigen::Vector3f));
  if (has_intensity) {
    cloud.intensity.resize(n);
    std::memcpy(cloud.intensity.data(), in.data() + n * sizeof(Eigen::Vector3f), n * sizeof(float));
  }
  return cloud;
}

}  // namespace

absl::StatusOr<PointCloud> DecodeDracoIsolated(absl::string_view bytes,
                                               const DracoDecodeLimits& limits) {
  absl::StatusOr<DracoHeader> header = InspectDraco(bytes, limits);  // validate first
  if (!header.ok()) return header.status();
  IsolatedCallLimits bounds;
  bounds.timeout_ms = kDracoDecodeTimeoutMs;
  bounds.memory_budget_bytes =
      kDracoDecodeBaseBudgetBytes + kDracoDecodeBudgetBytesPerPoint * size_t{header->num_points};
  absl::StatusOr<std::string> answer =
      RunIsolated([&]() { return SerializeDecoded(DecodeDraco(bytes, limits)); }, bounds);
  if (!answer.ok()) {
    if (answer.status().code() == absl::StatusCode::kUnavailable) return answer.status();
    return absl::InvalidArgumentError(absl::StrCat(
        "Draco's decoder ", answer.status().message(), " on this payload (", bytes.size(),
        " bytes claiming ", header->num_points, " points): malformed or crafted"));
  }
  return ParseDecoded(*answer);
}

}  // namespace hybridmap::core
