// Sensor models: which rays a sensor casts (its pattern, sensor frame) and how true ranges
// become measurements (noise, quantisation, mixed pixels, amplitude, wrap-around, dropouts).
// Sensor frame: REP-103, x forward, y left, z up, origin at the optical centre.
#ifndef HYBRIDMAP_SIM_SENSORS_H_
#define HYBRIDMAP_SIM_SENSORS_H_

#include <Eigen/Core>
#include <cstdint>
#include <memory>
#include <random>
#include <string>
#include <vector>

#include "core/point_cloud.h"
#include "core/pose.h"
#include "sim/raycaster.h"

namespace hybridmap::sim {

// A SICK LMS200 on a rotating unit: a vertical 180° fan (nadir to zenith through +x) turned
// about the sensor's z axis, as in stop-and-scan 3D scanning. Defaults: the 30 m cm mode.
struct Lms200Options {
  double fan_step_deg = 0.5;       // angular resolution within the fan (361 beams)
  double rotation_deg = 360.0;     // how far the unit turns in one scan
  double rotation_step_deg = 1.0;  // fan positions: 360 → 129 960 rays a scan
  double max_range_m = 30.0;       // cm mode; returns beyond are dropped
  double min_range_m = 0.1;
  double sigma_m = 0.01;                 // Gaussian range noise, 1 σ
  double resolution_m = 0.01;            // ranges are reported in multiples of this (0: off)
  double mixed_pixel_jump_m = 0.15;      // neighbours differing more than this straddle an edge
  double mixed_pixel_probability = 0.5;  // chance such an edge yields a mixed pixel
  // The 8 m mm mode: 1 mm resolution, σ 5 mm.
  static Lms200Options MmMode();
};

enum class LowAmplitudeMode { kDrop, kNoise };

// A SwissRanger SR4000-like time-of-flight camera. Amplitude a = ρ·cos(θ)/r² (1 at 1 m on a
// perpendicular white surface); range noise σ = sigma_ref_m·sqrt(amplitude_ref / a), capped;
// measured range = true range modulo ambiguity_range_m (phase wrap-around); pixels with
// a < min_amplitude are dropped or become noise points along their ray (kNoise: range uniform
// in (0, noise_range_m), the cone of points from the origin the SR4000 paper describes).
struct Sr4000Options {
  int width = 176;
  int height = 144;
  double hfov_deg = 43.6;
  double vfov_deg = 34.6;
  double ambiguity_range_m = 10.0;
  double trace_range_m = 40.0;  // rays are traced this far (beyond, no return)
  double amplitude_ref = 0.25;  // amplitude at 2 m on white, normal incidence
  double sigma_ref_m = 0.005;   // σ at amplitude_ref
  double sigma_max_m = 0.25;
  double min_amplitude = 0.004;  // ρ 0.6 at normal incidence: ~12 m
  LowAmplitudeMode low_amplitude = LowAmplitudeMode::kNoise;
  double noise_range_m = 1.5;
  double mixed_pixel_jump_m = 0.15;
  double mixed_pixel_probability = 0.5;
};

// Ground-truth labels of points that belong to no surface.
inline constexpr int32_t kLabelNoise = -1;       // a low-amplitude ToF pixel's noise point
inline constexpr int32_t kLabelMixedPixel = -2;  // a range between two surfaces at an edge

class SensorModel {
 public:
  virtual ~SensorModel() = default;
  virtual std::string name() const = 0;
  // Unit ray directions (sensor frame), row-major; rays i and i+1 of one row are neighbours.
  virtual const std::vector<Eigen::Vector3f>& directions() const = 0;
  virtual int cols() const = 0;
  // How far rays are traced.
  virtual float trace_range_m() const = 0;
  // Where the sensor sits on the robot (base ← sensor) by default.
  virtual core::Pose default_extrinsic() const = 0;
  // True hits (one per direction) → measured scan in the sensor frame, with intensity (0..1).
  // `reflectivity[s]` is surface s's reflectivity. Draws from `rng` in a fixed order. When
  // `labels` is given it gets one label per point: the surface index the return came from,
  // kLabelMixedPixel or kLabelNoise.
  virtual core::PointCloud Measure(const std::vector<RayHit>& hits,
                                   const std::vector<float>& reflectivity, std::mt19937_64* rng,
                                   std::vector<int32_t>* labels = nullptr) const = 0;
};

std::unique_ptr<SensorModel> MakeLms200(const Lms200Options& options = {});
std::unique_ptr<SensorModel> MakeSr4000(const Sr4000Options& options = {});

// Mixed pixels: neighbours (i, i+1) of a row straddle a depth edge when their ranges differ by
// more than `jump_m` plus twice what a continuous surface at their incidence angle would give
// over `step_rad` (so slanted floors are not edges). With `probability` one of the two (chosen
// at random) then gets a range uniformly between theirs. Exposed for tests; both models apply
// it to true ranges before noise.
void MixEdgePixels(const std::vector<RayHit>& hits, int cols, double step_rad, double jump_m,
                   double probability, std::mt19937_64* rng, std::vector<float>* ranges);

}  // namespace hybridmap::sim

#endif  // HYBRIDMAP_SIM_SENSORS_H_
