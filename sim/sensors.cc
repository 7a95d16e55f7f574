#include "sim/sensors.h"

#include <algorithm>
#include <cmath>

namespace hybridmap::sim {
namespace {

constexpr double kDegToRad = M_PI / 180.0;
// Where the sensors sit on the robot (base ← sensor).
constexpr double kLms200MountHeightM = 0.9;
constexpr double kSr4000MountHeightM = 1.4;  // as in the SR4000 mapping paper
constexpr double kSr4000MountBackM = 0.77;

// A return whose range MixEdgePixels changed is a mixed pixel; any other is its surface's.
int32_t Label(const RayHit& hit, float range_m) {
  return range_m == hit.range_m ? hit.surface : kLabelMixedPixel;
}

float Quantise(float r, double resolution_m) {
  if (resolution_m <= 0.0) return r;
  return static_cast<float>(std::round(r / resolution_m) * resolution_m);
}

class Lms200 final : public SensorModel {
 public:
  explicit Lms200(const Lms200Options& o) : options_(o) {
    const int beams = static_cast<int>(std::lround(180.0 / o.fan_step_deg)) + 1;
    const int fans =
        std::max(1, static_cast<int>(std::lround(o.rotation_deg / o.rotation_step_deg)));
    cols_ = beams;
    directions_.reserve(static_cast<size_t>(beams) * fans);
    for (int f = 0; f < fans; ++f) {
      const double azimuth = f * o.rotation_step_deg * kDegToRad;
      for (int b = 0; b < beams; ++b) {
        const double elevation = (-90.0 + b * o.fan_step_deg) * kDegToRad;
        directions_.emplace_back(static_cast<float>(std::cos(elevation) * std::cos(azimuth)),
                                 static_cast<float>(std::cos(elevation) * std::sin(azimuth)),
                                 static_cast<float>(std::sin(elevation)));
      }
    }
  }
  std::string name() const override { return "lms200"; }
  const std::vector<Eigen::Vector3f>& directions() const override { return directions_; }
  int cols() const override { return cols_; }
  float trace_range_m() const override { return static_cast<float>(options_.max_range_m + 1.0); }
  core::Pose default_extrinsic() const override {
    core::Pose p;
    p.translation = Eigen::Vector3d(0.0, 0.0, kLms200MountHeightM);
    return p;
  }
  core::PointCloud Measure(const std::vector<RayHit>& hits, const std::vector<float>& reflectivity,
                           std::mt19937_64* rng, std::vector<int32_t>* labels) const override {
    if (labels != nullptr) labels->clear();
    std::vector<float> ranges;
    MixEdgePixels(hits, cols_, options_.fan_step_deg * kDegToRad, options_.mixed_pixel_jump_m,
                  options_.mixed_pixel_probability, rng, &ranges);
    std::normal_distribution<float> noise(0.0f, static_cast<float>(options_.sigma_m));
    core::PointCloud cloud;
    cloud.points.reserve(hits.size());
    cloud.intensity.reserve(hits.size());
    for (size_t i = 0; i < hits.size(); ++i) {
      const RayHit& h = hits[i];
      if (!h.hit() || ranges[i] > options_.max_range_m || ranges[i] < options_.min_range_m)
        continue;
      const float r = Quantise(ranges[i] + noise(*rng), options_.resolution_m);
      if (r < options_.min_range_m || r > options_.max_range_m) continue;
      cloud.points.push_back(directions_[i] * r);
      if (labels != nullptr) labels->push_back(Label(h, ranges[i]));
      cloud.intensity.push_back(
          std::clamp(reflectivity[static_cast<size_t>(h.surface)] * h.cos_incidence, 0.0f, 1.0f));
    }
    return cloud;
  }

 private:
  Lms200Options options_;
  std::vector<Eigen::Vector3f> directions_;
  int cols_ = 0;
};

class Sr4000 final : public SensorModel {
 public:
  explicit Sr4000(const Sr4000Options& o) : options_(o) {
    const double fx = 0.5 * o.width / std::tan(0.5 * o.hfov_deg * kDegToRad);
    const double fy = 0.5 * o.height / std::tan(0.5 * o.vfov_deg * kDegToRad);
    directions_.reserve(static_cast<size_t>(o.width) * o.height);
    for (int v = 0; v < o.height; ++v) {
      for (int u = 0; u < o.width; ++u) {  // row 0 at the top, column 0 on the left
        const Eigen::Vector3d d(1.0, -(u + 0.5 - 0.5 * o.width) / fx,
                                -(v + 0.5 - 0.5 * o.height) / fy);
        directions_.push_back(d.normalized().cast<float>());
      }
    }
  }
  std::string name() const override { return "sr4000"; }
  const std::vector<Eigen::Vector3f>& directions() const override { return directions_; }
  int cols() const override { return options_.width; }
  float trace_range_m() const override { return static_cast<float>(options_.trace_range_m); }
  core::Pose default_extrinsic() const override {
    core::Pose p;
    p.translation = Eigen::Vector3d(-kSr4000MountBackM, 0.0, kSr4000MountHeightM);
    return p;
  }
  core::PointCloud Measure(const std::vector<RayHit>& hits, const std::vector<float>& reflectivity,
                           std::mt19937_64* rng, std::vector<int32_t>* labels) const override {
    if (labels != nullptr) labels->clear();
    std::vector<float> ranges;
    MixEdgePixels(hits, options_.width, options_.hfov_deg * kDegToRad / options_.width,
                  options_.mixed_pixel_jump_m, options_.mixed_pixel_probability, rng, &ranges);
    std::normal_distribution<double> unit_noise(0.0, 1.0);
    std::uniform_real_distribution<double> noise_range(0.0, options_.noise_range_m);
    core::PointCloud cloud;
    cloud.points.reserve(hits.size());
    cloud.intensity.reserve(hits.size());
    for (size_t i = 0; i < hits.size(); ++i) {
      const RayHit& h = hits[i];
      double amplitude = 0.0;
      if (h.hit()) {
        const double r = std::max(static_cast<double>(ranges[i]), 0.05);
        amplitude = reflectivity[static_cast<size_t>(h.surface)] * h.cos_incidence / (r * r);
      }
      double measured = 0.0;
      int32_t label = kLabelNoise;
      if (amplitude < options_.min_amplitude) {
        if (options_.low_amplitude == LowAmplitudeMode::kDrop) continue;
        measured = noise_range(*rng);
      } else {
        label = Label(h, ranges[i]);
        const double sigma =
            std::min(options_.sigma_max_m,
                     options_.sigma_ref_m * std::sqrt(options_.amplitude_ref / amplitude));
        measured = std::fmod(static_cast<double>(ranges[i]), options_.ambiguity_range_m) +
                   sigma * unit_noise(*rng);
      }
      if (measured <= 0.0) continue;
      cloud.points.push_back(directions_[i] * static_cast<float>(measured));
      if (labels != nullptr) labels->push_back(label);
      cloud.intensity.push_back(
          static_cast<float>(std::min(1.0, amplitude / options_.amplitude_ref)));
    }
    return cloud;
  }

 private:
  Sr4000Options options_;
  std::vector<Eigen::Vector3f> directions_;
};

}  // namespace

Lms200Options Lms200Options::MmMode() {
  Lms200Options o;
  o.max_range_m = 8.0;
  o.sigma_m = 0.005;
  o.resolution_m = 0.001;
  return o;
}

void MixEdgePixels(const std::vector<RayHit>& hits, int cols, double step_rad, double jump_m,
                   double probability, std::mt19937_64* rng, std::vector<float>* ranges) {
  ranges->resize(hits.size());
  for (size_t i = 0; i < hits.size(); ++i) (*ranges)[i] = hits[i].range_m;
  if (probability <= 0.0 || cols < 2) return;
  std::uniform_real_distribution<float> unit(0.0f, 1.0f);
  for (size_t i = 0; i + 1 < hits.size(); ++i) {
    if (static_cast<int>((i + 1) % static_cast<size_t>(cols)) == 0) continue;  // row boundary
    const RayHit& a = hits[i];
    const RayHit& b = hits[i + 1];
    if (!a.hit() || !b.hit()) continue;
    const float jump = std::abs(a.range_m - b.range_m);
    if (jump <= jump_m) continue;
    const float c = std::max(std::min(a.cos_incidence, b.cos_incidence), 0.02f);
    const float slope =
        std::max(a.range_m, b.range_m) * static_cast<float>(step_rad) * std::sqrt(1.0f - c * c) / c;
    if (jump <= jump_m + 2.0f * slope) continue;
    if (unit(*rng) >= probability) continue;
    const size_t target = unit(*rng) < 0.5f ? i : i + 1;
    const float lo = std::min(a.range_m, b.range_m);
    const float hi = std::max(a.range_m, b.range_m);
    (*ranges)[target] = lo + unit(*rng) * (hi - lo);
  }
}

std::unique_ptr<SensorModel> MakeLms200(const Lms200Options& options) {
  return std::make_unique<Lms200>(options);
}
std::unique_ptr<SensorModel> MakeSr4000(const Sr4000Options& options) {
  return std::make_unique<Sr4000>(options);
}

}  // namespace hybridmap::sim
