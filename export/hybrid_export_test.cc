#include "export/hybrid_export.h"

#include <gtest/gtest.h>

#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>

#include "core/ply_mesh.h"
#include "core/testing/hybrid_fixture.h"

namespace hybridmap::exports {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

// Runs `command`, returns its stdout and sets *status to its exit status.
std::string Run(const std::string& command, int* status) {
  std::string out;
  FILE* p = popen(command.c_str(), "r");
  if (p == nullptr) {
    *status = -1;
    return out;
  }
  char buf[4096];
  size_t n = 0;
  while ((n = fread(buf, 1, sizeof(buf), p)) > 0) out.append(buf, n);
  const int rc = pclose(p);
  *status = WIFEXITED(rc) ? WEXITSTATUS(rc) : -1;
  return out;
}

json Check(const std::string& kind, const std::string& path) {
  int status = 0;
  const std::string out =
      Run("/usr/bin/python3 " HYBRIDMAP_EXPORT_CHECKER " " + kind + " '" + path + "'", &status);
  EXPECT_EQ(status, 0) << "independent reader failed on " << path
                       << " (python3-open3d missing? run scripts/setup)";
  return json::parse(out, nullptr, false);
}

json ValidateGltf(const std::string& path) {
  int status = 0;
  const std::string out =
      Run(std::string(HYBRIDMAP_NODE) + " " HYBRIDMAP_GLTF_VALIDATOR " '" + path + "'", &status);
  EXPECT_NE(status, 2) << "glTF validator could not run (npm ci --prefix tools: scripts/setup)";
  return json::parse(out, nullptr, false);
}

class ExportTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() /
           ("hybridmap_export_test_" + std::to_string(::getpid()) + "_" +
            ::testing::UnitTest::GetInstance()->current_test_info()->name());
    fs::create_directories(dir_);
    map_ = core::testing::MakeTestHybridMap();
    absl::StatusOr<ModelLibrary> lib = LoadModelLibrary(HYBRIDMAP_MODELS_DIR, {"chair", "desk"});
    ASSERT_TRUE(lib.ok()) << lib.status();
    library_ = *lib;
    options_.map_name = "lab";
    options_.version = 7;
    for (const auto& p : map_.planes) inliers_ += p.inliers.size();
  }
  void TearDown() override { fs::remove_all(dir_); }

  std::string Path(const std::string& name) const { return (dir_ / name).string(); }
  size_t ModelVertices() const {
    return library_.at("chair").mesh.vertices.size() + library_.at("desk").mesh.vertices.size();
  }
  size_t ModelTriangles() const {
    return library_.at("chair").mesh.triangles.size() + library_.at("desk").mesh.triangles.size();
  }

  fs::path dir_;
  core::HybridMap map_;
  ModelLibrary library_;
  ExportOptions options_;
  size_t inliers_ = 0;
};

TEST_F(ExportTest, LibraryModelsAreReadWithTheirCounts) {
  EXPECT_EQ(library_.at("chair").mesh.vertices.size(), 739u);  // models/chair.json
  EXPECT_EQ(library_.at("chair").mesh.triangles.size(), 1486u);
  EXPECT_EQ(library_.at("desk").mesh.triangles.size(), 1705u);
  EXPECT_EQ(library_.at("desk").class_name, "desk");
  EXPECT_FALSE(library_.at("chair").vrml_path.empty());
  EXPECT_EQ(LoadModelLibrary(HYBRIDMAP_MODELS_DIR, {"no_such_model"}).status().code(),
            absl::StatusCode::kNotFound);
}

TEST_F(ExportTest, GltfPassesTheKhronosValidator) {
  const std::string path = Path("scene.glb");
  absl::StatusOr<ExportResult> r =
      ExportHybridMap(map_, library_, ExportFormat::kGltf, path, options_);
  ASSERT_TRUE(r.ok()) << r.status();
  EXPECT_TRUE(r->objects_without_model.empty());
  const json report = ValidateGltf(path);
  ASSERT_TRUE(report.is_object());
  EXPECT_EQ(report["issues"]["numErrors"], 0) << report["issues"].dump(1);
  EXPECT_EQ(report["issues"]["numWarnings"], 0) << report["issues"].dump(1);
  // The validator's own counts: one draw call per plane, per object and per mesh.
  EXPECT_EQ(report["info"]["drawCallCount"],
            map_.planes.size() + map_.objects.size() + map_.meshes.size());
  EXPECT_EQ(report["info"]["totalTriangleCount"], ModelTriangles() + 12);
  EXPECT_EQ(report["info"]["totalVertexCount"], inliers_ + ModelVertices() + 8);
}

TEST_F(ExportTest, DracoGltfPassesTheValidatorAndDecodes) {
  const std::string plain = Path("plain.glb"), draco = Path("draco.glb");
  ASSERT_TRUE(ExportHybridMap(map_, library_, ExportFormat::kGltf, plain, options_).ok());
  options_.gltf_draco = true;
  absl::StatusOr<ExportResult> r =
      ExportHybridMap(map_, library_, ExportFormat::kGltf, draco, options_);
  ASSERT_TRUE(r.ok()) << r.status();
  const json report = ValidateGltf(draco);
  ASSERT_TRUE(report.is_object());
  EXPECT_EQ(report["issues"]["numErrors"], 0) << report["issues"].dump(1);
  EXPECT_LT(fs::file_size(draco), fs::file_size(plain)) << "Draco should shrink the meshes";
  // Read the JSON chunk back: the extension is declared and every triangle primitive uses it.
  std::ifstream in(draco, std::ios::binary);
  std::string glb((std::istreambuf_iterator<char>(in)), {});
  uint32_t json_len = 0;
  std::memcpy(&json_len, glb.data() + 12, 4);
  const json doc = json::parse(glb.substr(20, json_len));
  EXPECT_EQ(doc["extensionsRequired"][0], "KHR_draco_mesh_compression");
  int compressed = 0;
  for (const auto& mesh : doc["meshes"]) {
    for (const auto& prim : mesh["primitives"]) {
      if (prim["mode"] == 4) {
        EXPECT_TRUE(prim["extensions"].contains("KHR_draco_mesh_compression"));
        ++compressed;
      }
    }
  }
  EXPECT_EQ(compressed, 3);  // chair, desk, the box mesh
  // Object nodes carry the poses.
  int objects = 0;
  for (const auto& node : doc["nodes"]) {
    if (node.contains("extras") && node["extras"].value("layer", "") == "objects") {
      const auto& want = node["name"] == "obj-000001" ? map_.objects[0] : map_.objects[1];
      EXPECT_DOUBLE_EQ(node["translation"][0].get<double>(), want.pose.translation.x());
      EXPECT_DOUBLE_EQ(node["rotation"][2].get<double>(), want.pose.rotation.z());
      ++objects;
    }
  }
  EXPECT_EQ(objects, 2);
}

TEST_F(ExportTest, PlyReadsBackInOpen3d) {
  const std::string path = Path("scene.ply");
  ASSERT_TRUE(ExportHybridMap(map_, library_, ExportFormat::kPly, path, options_).ok());
  const json got = Check("ply", path);
  ASSERT_TRUE(got.is_object());
  EXPECT_EQ(got["vertices"], inliers_ + ModelVertices() + 8);
  EXPECT_EQ(got["triangles"], ModelTriangles() + 12);
  EXPECT_EQ(got["cloud_points"], got["vertices"]);
  EXPECT_TRUE(got["has_colours"]);
  for (int k = 0; k < 3; ++k) {
    EXPECT_NEAR(got["bounds"]["min"][k].get<double>(), 0.0, 1e-6);
  }
  EXPECT_NEAR(got["bounds"]["max"][0].get<double>(), 10.0, 1e-5);
  EXPECT_NEAR(got["bounds"]["max"][1].get<double>(), 6.0, 1e-5);
  EXPECT_NEAR(got["bounds"]["max"][2].get<double>(), 3.0, 1e-5);
}

TEST_F(ExportTest, PcdReadsBackInOpen3d) {
  const std::string path = Path("scene.pcd");
  options_.include_clusters = true;
  ASSERT_TRUE(ExportHybridMap(map_, library_, ExportFormat::kPcd, path, options_).ok());
  size_t clusters = 0;
  for (const auto& c : map_.clusters) clusters += c.points.size();
  const json got = Check("pcd", path);
  ASSERT_TRUE(got.is_object());
  EXPECT_EQ(got["points"], inliers_ + ModelVertices() + 8 + clusters);
  EXPECT_TRUE(got["has_colours"]);
  EXPECT_EQ(got["distinct_colours"], 6);  // floor, ceiling, wall, object, mesh, cluster
  EXPECT_NEAR(got["bounds"]["max"][0].get<double>(), 10.0, 1e-5);
}

TEST_F(ExportTest, XmlManifestNamesLayersFilesAndPoses) {
  const std::string path = Path("scene.xml");
  absl::StatusOr<ExportResult> r =
      ExportHybridMap(map_, library_, ExportFormat::kXml, path, options_);
  ASSERT_TRUE(r.ok()) << r.status();
  EXPECT_EQ(r->files.size(), 5u);  // manifest, structure.pcd, meshes.ply, 2 models
  const json got = Check("xml", path);
  ASSERT_TRUE(got.is_object());
  EXPECT_EQ(got["root"], "hybridmap_scene");
  EXPECT_EQ(got["map"], "lab");
  EXPECT_EQ(got["version"], "7");
  EXPECT_TRUE(got["layers"]["structure"]["exists"]);
  EXPECT_EQ(got["layers"]["structure"]["read"]["points"], inliers_);
  EXPECT_EQ(got["layers"]["meshes"]["read"]["triangles"], 12);
  ASSERT_EQ(got["planes"].size(), map_.planes.size());
  for (size_t i = 0; i < map_.planes.size(); ++i) {
    EXPECT_EQ(got["planes"][i]["id"], map_.planes[i].id);
    EXPECT_EQ(got["planes"][i]["points"], map_.planes[i].inliers.size());
    EXPECT_EQ(got["planes"][i]["outline"], map_.planes[i].outline.size());
    for (int k = 0; k < 4; ++k) {
      EXPECT_EQ(got["planes"][i]["coefficients"][k].get<double>(), map_.planes[i].coefficients[k]);
    }
  }
  ASSERT_EQ(got["objects"].size(), map_.objects.size());
  for (size_t i = 0; i < map_.objects.size(); ++i) {
    const auto& o = got["objects"][i];
    const auto& want = map_.objects[i];
    EXPECT_EQ(o["id"], want.id);
    EXPECT_EQ(o["model_id"], want.model_id);
    EXPECT_TRUE(o["model_exists"]);
    for (int k = 0; k < 3; ++k) {
      EXPECT_EQ(o["position"][k].get<double>(), want.pose.translation[k]);  // exact (%.17g)
      EXPECT_EQ(o["size"][k].get<double>(), want.size[k]);
    }
    EXPECT_EQ(o["orientation"][3].get<double>(), want.pose.rotation.w());
  }
}

TEST_F(ExportTest, ObjectsWithoutModelBecomeBoxesAndBadInputIsRefused) {
  map_.objects[1].model_id = "not_in_library";
  absl::StatusOr<ExportResult> r =
      ExportHybridMap(map_, library_, ExportFormat::kPly, Path("box.ply"), options_);
  ASSERT_TRUE(r.ok()) << r.status();
  ASSERT_EQ(r->objects_without_model.size(), 1u);
  EXPECT_EQ(r->objects_without_model[0], "obj-000002");
  EXPECT_EQ(Check("ply", Path("box.ply"))["triangles"],
            library_.at("chair").mesh.triangles.size() + 12 + 12);

  core::HybridMap bad = map_;
  bad.meshes[0].triangles[2][0] = 99;
  EXPECT_EQ(ExportHybridMap(bad, library_, ExportFormat::kGltf, Path("bad.glb"), options_)
                .status()
                .code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(ExportHybridMap(map_, library_, ExportFormat::kPcd, "/nonexistent/dir/x.pcd", options_)
                .status()
                .code(),
            absl::StatusCode::kFailedPrecondition);
  ExportFormat f;
  EXPECT_TRUE(ParseExportFormat("gltf", &f));
  EXPECT_EQ(f, ExportFormat::kGltf);
  EXPECT_FALSE(ParseExportFormat("obj", &f));
}

// The PLY reader (core/ply_mesh.h) on the library's own binary files and on uploads' ASCII.
TEST(PlyMeshTest, AsciiAndBinaryAndBadInput) {
  using core::ParsePlyMesh;
  const std::string ascii =
      "ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\n"
      "property float z\nproperty uchar red\nelement face 2\nproperty list uchar int "
      "vertex_indices\n"
      "end_header\n0 0 0 1\n1 0 0 1\n1 1 0 1\n0 1 0 1\n3 0 1 2\n3 0 2 3\n";
  absl::StatusOr<core::TriangleMesh> m = ParsePlyMesh(ascii, 100, 100);
  ASSERT_TRUE(m.ok()) << m.status();
  EXPECT_EQ(m->vertices.size(), 4u);
  ASSERT_EQ(m->triangles.size(), 2u);
  EXPECT_EQ(m->triangles[1], Eigen::Vector3i(0, 2, 3));
  EXPECT_EQ(m->vertices[2], Eigen::Vector3f(1, 1, 0));

  EXPECT_EQ(ParsePlyMesh(ascii, 3, 100).status().code(), absl::StatusCode::kResourceExhausted);
  std::string out_of_range = ascii;
  out_of_range.replace(out_of_range.rfind("3 0 2 3"), 7, "3 0 2 9");
  auto s = ParsePlyMesh(out_of_range, 100, 100).status();
  EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(s.message().find("refers to vertex 9"), std::string::npos) << s;
  EXPECT_EQ(ParsePlyMesh(ascii.substr(0, ascii.size() - 8), 100, 100).status().code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(ParsePlyMesh("solid cube\n", 100, 100).status().code(),
            absl::StatusCode::kInvalidArgument);
  std::string quad = ascii;
  quad.replace(quad.rfind("3 0 2 3"), 7, "4 0 1 2 3");
  EXPECT_NE(ParsePlyMesh(quad, 100, 100).status().message().find("triangles only"),
            std::string::npos);
  // The binary library file, truncated anywhere in the body: refused, never a crash.
  std::ifstream in(std::string(HYBRIDMAP_MODELS_DIR) + "/stool.ply", std::ios::binary);
  std::string bin((std::istreambuf_iterator<char>(in)), {});
  ASSERT_TRUE(ParsePlyMesh(bin, 1u << 20, 1u << 20).ok());
  for (size_t cut = bin.find("end_header") + 11; cut < bin.size(); cut += 997) {
    EXPECT_FALSE(ParsePlyMesh(bin.substr(0, cut), 1u << 20, 1u << 20).ok()) << cut;
  }
}

}  // namespace
}  // namespace hybridmap::exports
