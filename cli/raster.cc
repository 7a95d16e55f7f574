#include "cli/raster.h"

#include <png.h>
#include <stb/stb_easy_font.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <memory>

#include "absl/strings/str_cat.h"

namespace hybridmap::cli {
namespace {

// stb_easy_font's glyph cell height and its vertex size (x, y, z floats + 4 colour bytes).
constexpr int kFontHeight = 12;
constexpr size_t kFontVertexBytes = 16;
// The font's vertex buffer per character (its documentation: ~270 bytes on average).
constexpr size_t kFontBytesPerChar = 1024;

}  // namespace

Raster::Raster(uint32_t width, uint32_t height, Rgb background)
    : width_(width), height_(height), rgb_(static_cast<size_t>(width) * height * 3) {
  for (size_t i = 0; i < rgb_.size(); i += 3)
    std::copy(background.begin(), background.end(), &rgb_[i]);
}

Rgb Raster::At(uint32_t x, uint32_t y) const {
  const size_t i = (static_cast<size_t>(y) * width_ + x) * 3;
  return {rgb_[i], rgb_[i + 1], rgb_[i + 2]};
}

void Raster::Set(int x, int y, Rgb c) {
  if (x < 0 || y < 0 || x >= static_cast<int>(width_) || y >= static_cast<int>(height_)) return;
  std::copy(c.begin(), c.end(), &rgb_[(static_cast<size_t>(y) * width_ + x) * 3]);
}

void Raster::FillRect(int x0, int y0, int x1, int y1, Rgb c) {
  for (int y = std::max(y0, 0); y <= std::min(y1, static_cast<int>(height_) - 1); ++y) {
    for (int x = std::max(x0, 0); x <= std::min(x1, static_cast<int>(width_) - 1); ++x) {
      Set(x, y, c);
    }
  }
}

void Raster::Line(Eigen::Vector2d a, Eigen::Vector2d b, Rgb c, int thickness) {
  const double length = (b - a).norm();
  const int steps = std::max(1, static_cast<int>(std::ceil(length * 2.0)));
  const int r0 = -(thickness - 1) / 2, r1 = thickness / 2;
  for (int i = 0; i <= steps; ++i) {
    const Eigen::Vector2d p = a + (b - a) * (static_cast<double>(i) / steps);
    const int x = static_cast<int>(std::floor(p.x())), y = static_cast<int>(std::floor(p.y()));
    FillRect(x + r0, y + r0, x + r1, y + r1, c);
  }
}

void Raster::FillTriangle(const Eigen::Vector2d& a, const Eigen::Vector2d& b,
                          const Eigen::Vector2d& c, Rgb colour) {
  FillPolygon({a, b, c}, colour);
}

void Raster::FillPolygon(const std::vector<Eigen::Vector2d>& polygon, Rgb c) {
  if (polygon.size() < 3) return;
  double min_y = polygon[0].y(), max_y = polygon[0].y();
  for (const Eigen::Vector2d& p : polygon) {
    min_y = std::min(min_y, p.y());
    max_y = std::max(max_y, p.y());
  }
  const int y0 = std::max(0, static_cast<int>(std::floor(min_y)));
  const int y1 = std::min(static_cast<int>(height_) - 1, static_cast<int>(std::ceil(max_y)));
  std::vector<double> xs;
  for (int y = y0; y <= y1; ++y) {
    const double sy = y + 0.5;  // scan the pixel centres
    xs.clear();
    for (size_t i = 0; i < polygon.size(); ++i) {
      const Eigen::Vector2d& p = polygon[i];
      const Eigen::Vector2d& q = polygon[(i + 1) % polygon.size()];
      if ((p.y() <= sy) == (q.y() <= sy)) continue;
      xs.push_back(p.x() + (sy - p.y()) / (q.y() - p.y()) * (q.x() - p.x()));
    }
    std::sort(xs.begin(), xs.end());
    for (size_t i = 0; i + 1 < xs.size(); i += 2) {
      FillRect(static_cast<int>(std::lround(xs[i])), y,
               static_cast<int>(std::lround(xs[i + 1])) - 1, y, c);
    }
  }
}

int Raster::Text(int x, int y, const std::string& text, Rgb c, int scale) {
  std::string buffer_text = text;  // stb_easy_font takes char*
  std::vector<char> vertices(kFontBytesPerChar * (text.size() + 1));
  const int quads = stb_easy_font_print(0, 0, buffer_text.data(), nullptr, vertices.data(),
                                        static_cast<int>(vertices.size()));
  for (int q = 0; q < quads; ++q) {
    float v[2][2];  // the quad's top-left and bottom-right corners
    std::memcpy(v[0], &vertices[(q * 4) * kFontVertexBytes], sizeof(v[0]));
    std::memcpy(v[1], &vertices[(q * 4 + 2) * kFontVertexBytes], sizeof(v[1]));
    FillRect(x + static_cast<int>(v[0][0] * scale), y + static_cast<int>(v[0][1] * scale),
             x + static_cast<int>(v[1][0] * scale) - 1, y + static_cast<int>(v[1][1] * scale) - 1,
             c);
  }
  return TextWidth(text, scale);
}

int Raster::TextWidth(const std::string& text, int scale) {
  std::string copy = text;
  return stb_easy_font_width(copy.data()) * scale;
}

int Raster::TextHeight(int scale) { return kFontHeight * scale; }

void Raster::AppendBelow(const Raster& other, Rgb background) {
  Raster out(std::max(width_, other.width_), height_ + other.height_, background);
  for (uint32_t y = 0; y < height_; ++y) {
    for (uint32_t x = 0; x < width_; ++x)
      out.Set(static_cast<int>(x), static_cast<int>(y), At(x, y));
  }
  for (uint32_t y = 0; y < other.height_; ++y) {
    for (uint32_t x = 0; x < other.width_; ++x) {
      out.Set(static_cast<int>(x), static_cast<int>(height_ + y), other.At(x, y));
    }
  }
  *this = std::move(out);
}

absl::Status Raster::WritePng(const std::string& path) const {
  std::unique_ptr<FILE, int (*)(FILE*)> file(std::fopen(path.c_str(), "wb"), &std::fclose);
  if (!file) return absl::UnavailableError(absl::StrCat("cannot open ", path));
  png_structp png = png_create_write_struct(PNG_LIBPNG_VER_STRING, nullptr, nullptr, nullptr);
  png_infop info = png != nullptr ? png_create_info_struct(png) : nullptr;
  if (png == nullptr || info == nullptr) {
    png_destroy_write_struct(&png, &info);
    return absl::InternalError("libpng could not start");
  }
  if (setjmp(png_jmpbuf(png))) {
    png_destroy_write_struct(&png, &info);
    return absl::UnavailableError(absl::StrCat("libpng failed writing ", path));
  }
  png_init_io(png, file.get());
  png_set_IHDR(png, info, width_, height_, 8, PNG_COLOR_TYPE_RGB, PNG_INTERLACE_NONE,
               PNG_COMPRESSION_TYPE_DEFAULT, PNG_FILTER_TYPE_DEFAULT);
  png_write_info(png, info);
  for (uint32_t y = 0; y < height_; ++y) {
    png_write_row(png, const_cast<png_bytep>(&rgb_[static_cast<size_t>(y) * width_ * 3]));
  }
  png_write_end(png, nullptr);
  png_destroy_write_struct(&png, &info);
  return absl::OkStatus();
}

}  // namespace hybridmap::cli
