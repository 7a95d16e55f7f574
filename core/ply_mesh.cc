#include "core/ply_mesh.h"

#include <algorithm>
#include <cctype>
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <sstream>
#include <string>
#include <vector>

#include "absl/strings/str_cat.h"

namespace hybridmap::core {

namespace {

struct PlyProperty {
  std::string name, type, count_type;  // count_type non-empty for lists
};

int TypeSize(const std::string& t) {
  if (t == "char" || t == "uchar" || t == "int8" || t == "uint8") return 1;
  if (t == "short" || t == "ushort" || t == "int16" || t == "uint16") return 2;
  if (t == "int" || t == "uint" || t == "float" || t == "int32" || t == "uint32" || t == "float32")
    return 4;
  if (t == "double" || t == "float64") return 8;
  return 0;
}

double ReadBinary(const char* p, const std::string& t) {
  auto get = [p](auto v) {
    std::memcpy(&v, p, sizeof(v));
    return static_cast<double>(v);
  };
  if (t == "char" || t == "int8") return get(int8_t{});
  if (t == "uchar" || t == "uint8") return get(uint8_t{});
  if (t == "short" || t == "int16") return get(int16_t{});
  if (t == "ushort" || t == "uint16") return get(uint16_t{});
  if (t == "int" || t == "int32") return get(int32_t{});
  if (t == "uint" || t == "uint32") return get(uint32_t{});
  if (t == "float" || t == "float32") return get(float{});
  return get(double{});
}

// Reads numbers one by one from the body, binary or ASCII.
class PlyBody {
 public:
  PlyBody(absl::string_view body, bool ascii) : body_(body), ascii_(ascii) {}
  bool Next(const std::string& type, double* v) {
    if (ascii_) {
      while (pos_ < body_.size() && std::isspace(static_cast<unsigned char>(body_[pos_]))) ++pos_;
      if (pos_ >= body_.size()) return false;
      const std::string token(body_.substr(pos_, std::min<size_t>(64, body_.size() - pos_)));
      char* end = nullptr;
      *v = std::strtod(token.c_str(), &end);
      if (end == token.c_str()) return false;
      pos_ += static_cast<size_t>(end - token.c_str());
      return true;
    }
    const int n = TypeSize(type);
    if (body_.size() - pos_ < static_cast<size_t>(n)) return false;
    *v = ReadBinary(body_.data() + pos_, type);
    pos_ += static_cast<size_t>(n);
    return true;
  }

 private:
  absl::string_view body_;
  bool ascii_;
  size_t pos_ = 0;
};

constexpr absl::string_view kPlyEndHeader = "end_header\n";

absl::Status BadPly(const std::string& what) {
  return absl::InvalidArgumentError(absl::StrCat("PLY: ", what));
}

// What a PLY header declares: its format, element counts (-1: absent) and properties.
struct PlyLayout {
  std::string format;
  int64_t vertices = -1, faces = -1;
  std::vector<PlyProperty> vprops, fprops;
};

// The header's lines (before end_header) into `out`.
absl::Status ParsePlyHeader(absl::string_view text, PlyLayout* out) {
  std::istringstream header{std::string(text)};
  std::string line, element;
  while (std::getline(header, line)) {
    std::istringstream w(line);
    std::string word;
    w >> word;
    if (word == "format") {
      w >> out->format;
    } else if (word == "element") {
      int64_t n = -1;
      w >> element >> n;
      if (n < 0) return BadPly(absl::StrCat("element '", element, "' has no count"));
      if (element == "vertex")
        out->vertices = n;
      else if (element == "face")
        out->faces = n;
      else
        return BadPly(absl::StrCat("unsupported element '", element, "' (vertex and face only)"));
    } else if (word == "property") {
      PlyProperty p;
      w >> p.type;
      if (p.type == "list") w >> p.count_type >> p.type;
      w >> p.name;
      if (TypeSize(p.type) == 0 || (!p.count_type.empty() && TypeSize(p.count_type) == 0)) {
        return BadPly(absl::StrCat("unknown property type in '", line, "'"));
      }
      (element == "vertex" ? out->vprops : out->fprops).push_back(p);
    }
  }
  return absl::OkStatus();
}

// The fewest bytes a body of layout `l` can take: binary, every declared element at its types'
// sizes (a face at least its count and three indices); ASCII, one character per number. In double:
// a header may declare any count.
double MinimumBodyBytes(const PlyLayout& l) {
  const bool ascii = l.format == "ascii";
  double vertex = 0;
  for (const PlyProperty& p : l.vprops) vertex += ascii ? 1 : TypeSize(p.type);
  const double face =
      ascii ? 4 : TypeSize(l.fprops[0].count_type) + 3.0 * TypeSize(l.fprops[0].type);
  return vertex * static_cast<double>(std::max<int64_t>(l.vertices, 0)) +
         face * static_cast<double>(std::max<int64_t>(l.faces, 0));
}

// A layout ParsePlyMesh reads: binary little-endian or ASCII, vertices starting with x y z, faces
// with one list of indices, counts the body can hold (checked before anything is allocated: a
// 150-byte file once declared `element vertex 100000000000`), within the limits.
absl::Status CheckPlyLayout(const PlyLayout& l, size_t body_bytes, uint32_t max_vertices,
                            uint32_t max_faces) {
  if (l.format != "binary_little_endian" && l.format != "ascii") {
    return BadPly(
        absl::StrCat("format '", l.format, "' is not supported (binary_little_endian, ascii)"));
  }
  if (l.vprops.size() < 3 || l.vprops[0].name != "x" || l.vprops[1].name != "y" ||
      l.vprops[2].name != "z" || !l.vprops[0].count_type.empty()) {
    return BadPly("vertex must start with x y z");
  }
  if (l.fprops.size() != 1 || l.fprops[0].count_type.empty()) {
    return BadPly("face must have exactly one list property (vertex_indices)");
  }
  if (MinimumBodyBytes(l) > static_cast<double>(body_bytes)) {
    return BadPly(absl::StrCat("the header declares ", l.vertices, " vertices and ", l.faces,
                               " faces but only ", body_bytes, " bytes follow it"));
  }
  if (l.vertices <= 0 || l.faces <= 0) {
    return BadPly("needs a vertex and a face element, both non-empty");
  }
  if (l.vertices > max_vertices || l.faces > max_faces) {
    return absl::ResourceExhaustedError(absl::StrCat("PLY has ", l.vertices, " vertices and ",
                                                     l.faces, " faces; the limit is ", max_vertices,
                                                     " and ", max_faces));
  }
  return absl::OkStatus();
}

// The vertices' x y z (finite); their other properties are read and dropped.
absl::Status ReadPlyVertices(const PlyLayout& l, PlyBody* body, TriangleMesh* mesh) {
  mesh->vertices.resize(static_cast<size_t>(l.vertices));
  for (int64_t i = 0; i < l.vertices; ++i) {
    for (size_t k = 0; k < l.vprops.size(); ++k) {
      double v = 0;
      if (l.vprops[k].count_type.size() || !body->Next(l.vprops[k].type, &v)) {
        return BadPly(absl::StrCat("truncated in vertex ", i));
      }
      if (k < 3) {
        mesh->vertices[static_cast<size_t>(i)][static_cast<int>(k)] = static_cast<float>(v);
      }
    }
    if (!mesh->vertices[static_cast<size_t>(i)].allFinite()) {
      return BadPly(absl::StrCat("vertex ", i, " is not finite"));
    }
  }
  return absl::OkStatus();
}

// The faces, triangles only, each index below the vertex count.
absl::Status ReadPlyFaces(const PlyLayout& l, PlyBody* body, TriangleMesh* mesh) {
  mesh->triangles.resize(static_cast<size_t>(l.faces));
  for (int64_t f = 0; f < l.faces; ++f) {
    double n = 0;
    if (!body->Next(l.fprops[0].count_type, &n))
      return BadPly(absl::StrCat("truncated in face ", f));
    if (n != 3) return BadPly(absl::StrCat("face ", f, " has ", n, " corners; triangles only"));
    for (int k = 0; k < 3; ++k) {
      double idx = 0;
      if (!body->Next(l.fprops[0].type, &idx)) {
        return BadPly(absl::StrCat("truncated in face ", f));
      }
      if (idx < 0 || idx >= static_cast<double>(l.vertices)) {
        return BadPly(absl::StrCat("face ", f, " refers to vertex ", idx, " of ", l.vertices));
      }
      mesh->triangles[static_cast<size_t>(f)][k] = static_cast<int>(idx);
    }
  }
  return absl::OkStatus();
}

}  // namespace

absl::StatusOr<TriangleMesh> ParsePlyMesh(absl::string_view bytes, uint32_t max_vertices,
                                          uint32_t max_faces) {
  const size_t end = bytes.find(kPlyEndHeader);
  if (bytes.substr(0, 4) != "ply\n" && bytes.substr(0, 5) != "ply\r\n") {
    return BadPly("not a PLY file (no 'ply' magic line)");
  }
  if (end == absl::string_view::npos) return BadPly("no end_header line");
  PlyLayout layout;
  if (absl::Status s = ParsePlyHeader(bytes.substr(0, end), &layout); !s.ok()) return s;
  const absl::string_view body_bytes = bytes.substr(end + kPlyEndHeader.size());
  if (absl::Status s = CheckPlyLayout(layout, body_bytes.size(), max_vertices, max_faces);
      !s.ok()) {
    return s;
  }
  PlyBody body(body_bytes, layout.format == "ascii");
  TriangleMesh mesh;
  if (absl::Status s = ReadPlyVertices(layout, &body, &mesh); !s.ok()) return s;
  if (absl::Status s = ReadPlyFaces(layout, &body, &mesh); !s.ok()) return s;
  return mesh;
}

}  // namespace hybridmap::core
