// A small RGB raster for `hybridmap render`: pixels, lines, filled triangles and polygons, bitmap
// text (stb_easy_font), written as PNG (libpng). Coordinates are pixels, row 0 at the top; what
// falls outside the image is clipped.
#ifndef HYBRIDMAP_CLI_RASTER_H_
#define HYBRIDMAP_CLI_RASTER_H_

#include <Eigen/Core>
#include <array>
#include <cstdint>
#include <string>
#include <vector>

#include "absl/status/status.h"

namespace hybridmap::cli {

using Rgb = std::array<uint8_t, 3>;

class Raster {
 public:
  Raster(uint32_t width, uint32_t height, Rgb background);

  uint32_t width() const { return width_; }
  uint32_t height() const { return height_; }
  Rgb At(uint32_t x, uint32_t y) const;

  void Set(int x, int y, Rgb c);
  void FillRect(int x0, int y0, int x1, int y1, Rgb c);  // inclusive corners
  void Line(Eigen::Vector2d a, Eigen::Vector2d b, Rgb c, int thickness = 1);
  void FillTriangle(const Eigen::Vector2d& a, const Eigen::Vector2d& b, const Eigen::Vector2d& c,
                    Rgb colour);
  // Even-odd fill of a closed polygon (first vertex not repeated).
  void FillPolygon(const std::vector<Eigen::Vector2d>& polygon, Rgb c);
  // ASCII text, top-left at (x, y), each font pixel `scale` pixels. Returns its width in pixels.
  int Text(int x, int y, const std::string& text, Rgb c, int scale = 1);
  static int TextWidth(const std::string& text, int scale = 1);
  static int TextHeight(int scale = 1);

  // Appends `other` below this raster (widths may differ: the wider one sets it).
  void AppendBelow(const Raster& other, Rgb background);

  absl::Status WritePng(const std::string& path) const;

 private:
  uint32_t width_, height_;
  std::vector<uint8_t> rgb_;
};

}  // namespace hybridmap::cli

#endif  // HYBRIDMAP_CLI_RASTER_H_
