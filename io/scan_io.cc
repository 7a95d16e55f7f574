#include "io/scan_io.h"

#include <pcl/PCLPointCloud2.h>
#include <pcl/conversions.h>
#include <pcl/io/pcd_io.h>
#include <pcl/io/ply_io.h>
#include <pcl/point_cloud.h>
#include <pcl/point_types.h>

#include <algorithm>
#include <array>
#include <cctype>
#include <charconv>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <optional>
#include <system_error>

#include "absl/strings/ascii.h"
#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_split.h"
#include "absl/strings/string_view.h"
#include "core/isolated_call.h"

namespace hybridmap::io {
namespace {

namespace fs = std::filesystem;

enum class ScanFormat { kPcd, kPly };

absl::StatusOr<ScanFormat> FormatFromPath(const std::string& path) {
  const std::string ext = absl::AsciiStrToLower(fs::path(path).extension().string());
  if (ext == ".pcd") return ScanFormat::kPcd;
  if (ext == ".ply") return ScanFormat::kPly;
  return absl::InvalidArgumentError(
      absl::StrCat(path, ": unknown scan file extension '", ext, "' (expected .pcd or .ply)"));
}

// Reads one scalar field of a PCLPointCloud2 point as float, whatever its stored type.
std::optional<float> ReadScalar(const uint8_t* data, uint8_t datatype) {
  auto load = [data](auto value) {
    std::memcpy(&value, data, sizeof(value));
    return static_cast<float>(value);
  };
  switch (datatype) {
    case pcl::PCLPointField::INT8:
      return load(int8_t{});
    case pcl::PCLPointField::UINT8:
      return load(uint8_t{});
    case pcl::PCLPointField::INT16:
      return load(int16_t{});
    case pcl::PCLPointField::UINT16:
      return load(uint16_t{});
    case pcl::PCLPointField::INT32:
      return load(int32_t{});
    case pcl::PCLPointField::UINT32:
      return load(uint32_t{});
    case pcl::PCLPointField::FLOAT32:
      return load(float{});
    case pcl::PCLPointField::FLOAT64:
      return load(double{});
    default:
      return std::nullopt;
  }
}

const pcl::PCLPointField* FindField(const pcl::PCLPointCloud2& blob, const std::string& name) {
  for (const auto& field : blob.fields) {
    if (field.name == name) return &field;
  }
  return nullptr;
}

// The bytes of one value of a PCLPointField type; 0 for an unknown type.
size_t ScalarBytes(uint8_t datatype) {
  switch (datatype) {
    case pcl::PCLPointField::INT8:
    case pcl::PCLPointField::UINT8:
      return 1;
    case pcl::PCLPointField::INT16:
    case pcl::PCLPointField::UINT16:
      return 2;
    case pcl::PCLPointField::INT32:
    case pcl::PCLPointField::UINT32:
    case pcl::PCLPointField::FLOAT32:
      return 4;
    case pcl::PCLPointField::FLOAT64:
      return 8;
    default:
      return 0;
  }
}

// Every field read lies inside a point, and every point inside the data (the header a file
// declares is not trusted: a PLY with a vertex of 0 bytes, or more points than bytes, is refused).
absl::Status CheckLayout(const std::string& path, const pcl::PCLPointCloud2& blob,
                         const std::array<const pcl::PCLPointField*, 3>& xyz,
                         const pcl::PCLPointField* intensity) {
  if (blob.point_step == 0) {
    return absl::InvalidArgumentError(absl::StrCat(path, ": points of 0 bytes"));
  }
  std::vector<const pcl::PCLPointField*> used(xyz.begin(), xyz.end());
  if (intensity != nullptr) used.push_back(intensity);
  for (const pcl::PCLPointField* field : used) {
    const size_t bytes = ScalarBytes(field->datatype);
    if (bytes == 0) {
      return absl::InvalidArgumentError(
          absl::StrCat(path, ": unsupported type of field ", field->name));
    }
    if (size_t{field->offset} + bytes > blob.point_step) {
      return absl::InvalidArgumentError(
          absl::StrCat(path, ": field ", field->name, " lies outside its point"));
    }
  }
  const size_t count = static_cast<size_t>(blob.width) * blob.height;
  if (count > blob.data.size() / blob.point_step) {
    return absl::InvalidArgumentError(absl::StrCat(path, ": truncated point data"));
  }
  return absl::OkStatus();
}

// Copies x y z (and intensity when present) out of a PCL blob, dropping non-finite points.
absl::StatusOr<core::PointCloud> FromBlob(const std::string& path,
                                          const pcl::PCLPointCloud2& blob) {
  const std::array<const pcl::PCLPointField*, 3> xyz = {FindField(blob, "x"), FindField(blob, "y"),
                                                        FindField(blob, "z")};
  for (const auto* field : xyz) {
    if (field == nullptr) {
      return absl::InvalidArgumentError(absl::StrCat(path, ": scan has no x, y and z fields"));
    }
  }
  const pcl::PCLPointField* intensity = FindField(blob, "intensity");
  if (absl::Status s = CheckLayout(path, blob, xyz, intensity); !s.ok()) return s;
  const size_t count = static_cast<size_t>(blob.width) * blob.height;
  core::PointCloud cloud;
  cloud.points.reserve(count);
  if (intensity != nullptr) cloud.intensity.reserve(count);
  for (size_t i = 0; i < count; ++i) {
    const uint8_t* point = blob.data.data() + i * blob.point_step;
    Eigen::Vector3f p;
    for (int axis = 0; axis < 3; ++axis) {
      const auto value = ReadScalar(point + xyz[axis]->offset, xyz[axis]->datatype);
      if (!value) {
        return absl::InvalidArgumentError(
            absl::StrCat(path, ": unsupported type of field ", xyz[axis]->name));
      }
      p[axis] = *value;
    }
    if (!p.allFinite()) continue;
    if (intensity != nullptr) {
      const auto value = ReadScalar(point + intensity->offset, intensity->datatype);
      if (!value) {
        return absl::InvalidArgumentError(absl::StrCat(path, ": unsupported intensity type"));
      }
      cloud.intensity.push_back(*value);
    }
    cloud.points.push_back(p);
  }
  return cloud;
}

// What the child process of ReadScanFile sends back: PCL's return code and the blob, as
// little-endian-in-memory integers (parent and child are the same binary) and raw bytes.
class BlobWriter {
 public:
  template <typename T>
  void Put(T value) {
    out_.append(reinterpret_cast<const char*>(&value), sizeof(value));
  }
  void PutBytes(const void* data, size_t size) {
    Put(static_cast<uint64_t>(size));
    out_.append(static_cast<const char*>(data), size);
  }
  std::string Take() { return std::move(out_); }

 private:
  std::string out_;
};

class BlobReader {
 public:
  explicit BlobReader(absl::string_view in) : in_(in) {}
  template <typename T>
  bool Get(T* value) {
    if (in_.size() < sizeof(T)) return false;
    std::memcpy(value, in_.data(), sizeof(T));
    in_.remove_prefix(sizeof(T));
    return true;
  }
  bool GetBytes(absl::string_view* bytes) {
    uint64_t size = 0;
    if (!Get(&size) || size > in_.size()) return false;
    *bytes = in_.substr(0, size);
    in_.remove_prefix(size);
    return true;
  }
  bool done() const { return in_.empty(); }

 private:
  absl::string_view in_;
};

std::string SerializeBlob(int rc, const pcl::PCLPointCloud2& blob) {
  BlobWriter w;
  w.Put(static_cast<int32_t>(rc));
  w.Put(blob.width);
  w.Put(blob.height);
  w.Put(blob.point_step);
  w.Put(static_cast<uint64_t>(blob.fields.size()));
  for (const pcl::PCLPointField& f : blob.fields) {
    w.PutBytes(f.name.data(), f.name.size());
    w.Put(f.offset);
    w.Put(f.datatype);
    w.Put(f.count);
  }
  w.PutBytes(blob.data.data(), blob.data.size());
  return w.Take();
}

// The blob a child sent; false when the bytes are not what SerializeBlob writes.
bool ParseBlob(absl::string_view bytes, int* rc, pcl::PCLPointCloud2* blob) {
  BlobReader r(bytes);
  int32_t code = 0;
  uint64_t fields = 0;
  if (!r.Get(&code) || !r.Get(&blob->width) || !r.Get(&blob->height) || !r.Get(&blob->point_step) ||
      !r.Get(&fields) || fields > bytes.size()) {
    return false;
  }
  for (uint64_t i = 0; i < fields; ++i) {
    pcl::PCLPointField f;
    absl::string_view name;
    if (!r.GetBytes(&name) || !r.Get(&f.offset) || !r.Get(&f.datatype) || !r.Get(&f.count)) {
      return false;
    }
    f.name = std::string(name);
    blob->fields.push_back(std::move(f));
  }
  absl::string_view data;
  if (!r.GetBytes(&data) || !r.done()) return false;
  blob->data.assign(data.begin(), data.end());
  *rc = code;
  return true;
}

// PCL's reader for `format` on `path`, in a child process (core/isolated_call.h): a reader that
// crashes on a malformed file ends the child, not this process.
absl::Status ReadBlobIsolated(const std::string& path, ScanFormat format,
                              pcl::PCLPointCloud2* blob) {
  const char* reader_name = format == ScanFormat::kPcd ? "PCD" : "PLY";
  absl::StatusOr<std::string> answer = core::RunIsolated([&path, format]() {
    pcl::PCLPointCloud2 read;
    int rc = 0;
    if (format == ScanFormat::kPcd) {
      rc = pcl::PCDReader().read(path, read);
    } else {
      rc = pcl::PLYReader().read(path, read);
    }
    return SerializeBlob(rc, read);
  });
  if (!answer.ok()) {
    return absl::InvalidArgumentError(absl::StrCat(path, ": not a readable scan file (PCL's ",
                                                   reader_name, " reader ",
                                                   answer.status().message(), " on it)"));
  }
  int rc = 0;
  if (!ParseBlob(*answer, &rc, blob)) {
    return absl::InternalError(absl::StrCat(path, ": the ", reader_name,
                                            " reader's child process sent a malformed answer"));
  }
  if (rc < 0) return absl::InvalidArgumentError(absl::StrCat(path, ": not a readable scan file"));
  return absl::OkStatus();
}

template <typename PointT>
pcl::PCLPointCloud2 ToBlob(const core::PointCloud& cloud) {
  pcl::PointCloud<PointT> pcl_cloud;
  pcl_cloud.resize(cloud.size());
  for (size_t i = 0; i < cloud.size(); ++i) {
    pcl_cloud[i].x = cloud.points[i].x();
    pcl_cloud[i].y = cloud.points[i].y();
    pcl_cloud[i].z = cloud.points[i].z();
    if constexpr (std::is_same_v<PointT, pcl::PointXYZI>)
      pcl_cloud[i].intensity = cloud.intensity[i];
  }
  pcl_cloud.width = static_cast<uint32_t>(cloud.size());
  pcl_cloud.height = 1;
  pcl_cloud.is_dense = true;
  pcl::PCLPointCloud2 blob;
  pcl::toPCLPointCloud2(pcl_cloud, blob);
  return blob;
}

absl::Status LineError(const std::string& path, int line, absl::string_view message) {
  return absl::InvalidArgumentError(absl::StrCat(path, ":", line, ": ", message));
}

// Splits a data line into whitespace-separated tokens; empty for blank and `#` comment lines.
std::vector<absl::string_view> Tokens(absl::string_view line) {
  line = absl::StripAsciiWhitespace(line);
  if (line.empty() || line.front() == '#') return {};
  return absl::StrSplit(line, absl::ByAnyChar(" \t"), absl::SkipEmpty());
}

// Parses "[-]S[.F]" decimal seconds into integer nanoseconds without going through a double.
absl::StatusOr<int64_t> ParseStampNs(absl::string_view text) {
  const bool negative = !text.empty() && text.front() == '-';
  if (negative) text.remove_prefix(1);
  const size_t dot = text.find('.');
  absl::string_view whole = text.substr(0, dot);
  absl::string_view frac =
      dot == absl::string_view::npos ? absl::string_view() : text.substr(dot + 1);
  const auto all_digits = [](absl::string_view s) {
    return std::all_of(s.begin(), s.end(), [](char c) { return c >= '0' && c <= '9'; });
  };
  if ((whole.empty() && frac.empty()) || !all_digits(whole) || !all_digits(frac)) {
    return absl::InvalidArgumentError(
        absl::StrCat("time stamp '", text, "' is not a decimal number"));
  }
  if (frac.size() > 9) {
    if (!std::all_of(frac.begin() + 9, frac.end(), [](char c) { return c == '0'; })) {
      return absl::InvalidArgumentError(
          absl::StrCat("time stamp '", text, "' has more than nanosecond precision"));
    }
    frac = frac.substr(0, 9);
  }
  constexpr int64_t kMaxSeconds = std::numeric_limits<int64_t>::max() / 1'000'000'000 - 1;
  int64_t seconds = 0;
  for (char c : whole) {
    seconds = seconds * 10 + (c - '0');
    if (seconds > kMaxSeconds) {
      return absl::InvalidArgumentError(absl::StrCat("time stamp '", text, "' is out of range"));
    }
  }
  int64_t nanos = 0;
  for (size_t i = 0; i < 9; ++i) nanos = nanos * 10 + (i < frac.size() ? frac[i] - '0' : 0);
  const int64_t total = seconds * 1'000'000'000 + nanos;
  return negative ? -total : total;
}

// Parses `tx ty tz qx qy qz qw`, validates, and normalises the quaternion.
absl::StatusOr<core::Pose> ParsePose(absl::Span<const absl::string_view> tokens) {
  std::array<double, 7> v{};
  for (size_t i = 0; i < 7; ++i) {
    if (!absl::SimpleAtod(tokens[i], &v[i])) {
      return absl::InvalidArgumentError(absl::StrCat("'", tokens[i], "' is not a number"));
    }
  }
  const Eigen::Vector3d translation(v[0], v[1], v[2]);
  const Eigen::Vector4d xyzw(v[3], v[4], v[5], v[6]);
  if (absl::Status status = core::ValidatePose(translation, xyzw, "pose"); !status.ok()) {
    return status;
  }
  core::Pose pose;
  pose.translation = translation;
  pose.rotation = Eigen::Quaterniond(v[6], v[3], v[4], v[5]).normalized();
  return pose;
}

// Shortest text that reads back as exactly the same double.
std::string FormatDouble(double value) {
  std::array<char, 32> buffer{};
  const auto result = std::to_chars(buffer.data(), buffer.data() + buffer.size(), value);
  return std::string(buffer.data(), result.ptr);
}

std::string FormatPose(const core::Pose& pose) {
  const auto& t = pose.translation;
  const auto& q = pose.rotation;
  return absl::StrCat(FormatDouble(t.x()), " ", FormatDouble(t.y()), " ", FormatDouble(t.z()), " ",
                      FormatDouble(q.x()), " ", FormatDouble(q.y()), " ", FormatDouble(q.z()), " ",
                      FormatDouble(q.w()));
}

absl::StatusOr<std::vector<std::string>> ReadLines(const std::string& path) {
  std::error_code ec;
  if (!fs::exists(path, ec)) return absl::NotFoundError(absl::StrCat(path, ": no such file"));
  std::ifstream in(path);
  if (!in) return absl::InvalidArgumentError(absl::StrCat(path, ": cannot open"));
  std::vector<std::string> lines;
  for (std::string line; std::getline(in, line);) lines.push_back(std::move(line));
  if (in.bad()) return absl::InvalidArgumentError(absl::StrCat(path, ": read error"));
  return lines;
}

absl::Status WriteText(const std::string& path, const std::string& text) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  out << text;
  out.flush();
  if (!out) return absl::InternalError(absl::StrCat(path, ": cannot write"));
  return absl::OkStatus();
}

}  // namespace

absl::StatusOr<core::PointCloud> ReadScanFile(const std::string& path) {
  absl::StatusOr<ScanFormat> format = FormatFromPath(path);
  if (!format.ok()) return format.status();
  std::error_code ec;
  if (!fs::is_regular_file(path, ec)) {
    return absl::NotFoundError(absl::StrCat(path, ": no such file"));
  }
  // PCL's readers crash on an empty file (they map it): refuse it first.
  if (fs::file_size(path, ec) == 0 || ec) {
    return absl::InvalidArgumentError(absl::StrCat(path, ": empty file (0 bytes), not a scan"));
  }
  pcl::PCLPointCloud2 blob;
  if (absl::Status s = ReadBlobIsolated(path, *format, &blob); !s.ok()) return s;
  return FromBlob(path, blob);
}

absl::Status WriteScanFile(const std::string& path, const core::PointCloud& cloud) {
  absl::StatusOr<ScanFormat> format = FormatFromPath(path);
  if (!format.ok()) return format.status();
  if (cloud.empty()) {
    return absl::InvalidArgumentError(absl::StrCat(path, ": refusing to write an empty cloud"));
  }
  if (cloud.has_intensity() && cloud.intensity.size() != cloud.size()) {
    return absl::InvalidArgumentError(absl::StrCat(path, ": ", cloud.intensity.size(),
                                                   " intensities for ", cloud.size(), " points"));
  }
  const pcl::PCLPointCloud2 blob =
      cloud.has_intensity() ? ToBlob<pcl::PointXYZI>(cloud) : ToBlob<pcl::PointXYZ>(cloud);
  int rc = 0;
  if (*format == ScanFormat::kPcd) {
    pcl::PCDWriter writer;
    rc = writer.writeBinary(path, blob);
  } else {
    pcl::PLYWriter writer;
    rc = writer.write(path, blob, Eigen::Vector4f::Zero(), Eigen::Quaternionf::Identity(),
                      /*binary=*/true, /*use_camera=*/false);
  }
  if (rc < 0) return absl::InternalError(absl::StrCat(path, ": cannot write scan file"));
  return absl::OkStatus();
}

absl::StatusOr<std::vector<StampedPose>> ReadTumFile(const std::string& path) {
  absl::StatusOr<std::vector<std::string>> lines = ReadLines(path);
  if (!lines.ok()) return lines.status();
  std::vector<StampedPose> poses;
  for (size_t i = 0; i < lines->size(); ++i) {
    const int line_no = static_cast<int>(i) + 1;
    const std::vector<absl::string_view> tokens = Tokens((*lines)[i]);
    if (tokens.empty()) continue;
    if (tokens.size() != 8) {
      return LineError(
          path, line_no,
          absl::StrCat("expected 8 values `t tx ty tz qx qy qz qw`, got ", tokens.size()));
    }
    absl::StatusOr<int64_t> stamp = ParseStampNs(tokens[0]);
    if (!stamp.ok()) return LineError(path, line_no, stamp.status().message());
    absl::StatusOr<core::Pose> pose = ParsePose(absl::MakeConstSpan(tokens).subspan(1));
    if (!pose.ok()) return LineError(path, line_no, pose.status().message());
    poses.push_back(StampedPose{*stamp, *pose});
  }
  return poses;
}

std::string FormatTumLine(const StampedPose& pose) {
  const uint64_t magnitude = pose.stamp_ns < 0 ? 0 - static_cast<uint64_t>(pose.stamp_ns)
                                               : static_cast<uint64_t>(pose.stamp_ns);
  std::string nanos = std::to_string(magnitude % 1'000'000'000);
  nanos.insert(0, 9 - nanos.size(), '0');
  return absl::StrCat(pose.stamp_ns < 0 ? "-" : "", magnitude / 1'000'000'000, ".", nanos, " ",
                      FormatPose(pose.pose));
}

absl::Status WriteTumFile(const std::string& path, const std::vector<StampedPose>& poses) {
  std::string text = "# t tx ty tz qx qy qz qw\n";
  for (const auto& pose : poses) absl::StrAppend(&text, FormatTumLine(pose), "\n");
  return WriteText(path, text);
}

absl::StatusOr<core::Pose> ReadExtrinsicFile(const std::string& path) {
  std::error_code ec;
  if (!fs::exists(path, ec)) return core::Pose::Identity();
  absl::StatusOr<std::vector<std::string>> lines = ReadLines(path);
  if (!lines.ok()) return lines.status();
  std::optional<core::Pose> extrinsic;
  for (size_t i = 0; i < lines->size(); ++i) {
    const int line_no = static_cast<int>(i) + 1;
    const std::vector<absl::string_view> tokens = Tokens((*lines)[i]);
    if (tokens.empty()) continue;
    if (extrinsic) return LineError(path, line_no, "more than one extrinsic line");
    if (tokens.size() != 7) {
      return LineError(
          path, line_no,
          absl::StrCat("expected 7 values `tx ty tz qx qy qz qw`, got ", tokens.size()));
    }
    absl::StatusOr<core::Pose> pose = ParsePose(tokens);
    if (!pose.ok()) return LineError(path, line_no, pose.status().message());
    extrinsic = *pose;
  }
  if (!extrinsic) return absl::InvalidArgumentError(absl::StrCat(path, ": no extrinsic line"));
  return *extrinsic;
}

absl::Status WriteExtrinsicFile(const std::string& path, const core::Pose& extrinsic) {
  return WriteText(
      path, absl::StrCat("# base <- sensor: tx ty tz qx qy qz qw\n", FormatPose(extrinsic), "\n"));
}

absl::StatusOr<std::vector<std::string>> ListScanFiles(const std::string& directory) {
  std::error_code ec;
  if (!fs::exists(directory, ec)) {
    return absl::NotFoundError(absl::StrCat(directory, ": no such directory"));
  }
  if (!fs::is_directory(directory, ec)) {
    return absl::InvalidArgumentError(absl::StrCat(directory, ": not a directory"));
  }
  std::vector<std::string> files;
  for (fs::directory_iterator it(directory, ec), end; !ec && it != end; it.increment(ec)) {
    if (!it->is_regular_file(ec)) continue;
    if (FormatFromPath(it->path().string()).ok()) files.push_back(it->path().string());
  }
  if (ec) return absl::InvalidArgumentError(absl::StrCat(directory, ": ", ec.message()));
  std::sort(files.begin(), files.end(), [](const std::string& a, const std::string& b) {
    return fs::path(a).filename() < fs::path(b).filename();
  });
  return files;
}

std::vector<core::Pose> PosesOf(const std::vector<StampedPose>& stamped) {
  std::vector<core::Pose> out;
  out.reserve(stamped.size());
  for (const StampedPose& p : stamped) out.push_back(p.pose);
  return out;
}

}  // namespace hybridmap::io
