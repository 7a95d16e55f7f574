#include "sim/mesh.h"

#include <gtest/gtest.h>

#include <cstdio>
#include <filesystem>
#include <fstream>

#include "core/file_io.h"

namespace hybridmap::sim {
namespace {

std::string TempPath(const std::string& name) {
  return (std::filesystem::temp_directory_path() /
          (std::to_string(::testing::UnitTest::GetInstance()->random_seed()) + "_" + name))
      .string();
}

TEST(MeshTest, BoxHasTwelveTrianglesAndItsBounds) {
  TriangleMesh m;
  m.AddBox(Eigen::Vector3f(-1, -2, 0), Eigen::Vector3f(1, 2, 3));
  EXPECT_EQ(m.triangles.size(), 12u);
  const Eigen::AlignedBox3f b = MeshBounds(m);
  EXPECT_EQ(b.min(), Eigen::Vector3f(-1, -2, 0));
  EXPECT_EQ(b.max(), Eigen::Vector3f(1, 2, 3));
}

TEST(MeshTest, BoxNormalsPointOutwards) {
  TriangleMesh m;
  m.AddBox(Eigen::Vector3f(-1, -1, -1), Eigen::Vector3f(1, 1, 1));
  for (const Eigen::Vector3i& t : m.triangles) {
    const Eigen::Vector3f a = m.vertices[t[0]], b = m.vertices[t[1]], c = m.vertices[t[2]];
    const Eigen::Vector3f n = (b - a).cross(c - a);
    EXPECT_GT(n.dot((a + b + c) / 3.0f), 0.0f);
  }
}

TEST(MeshTest, FitToBoxGivesExactExtentsOnTheFloor) {
  TriangleMesh m;
  m.AddCylinder(Eigen::Vector3f(5, 5, 5), 2.0f, 1.0f, 16);
  ASSERT_TRUE(FitToBox(Eigen::Vector3f(0.5f, 0.3f, 1.2f), &m).ok());
  const Eigen::AlignedBox3f b = MeshBounds(m);
  EXPECT_NEAR(b.min().x(), -0.25f, 1e-6f);
  EXPECT_NEAR(b.max().y(), 0.15f, 1e-6f);
  EXPECT_NEAR(b.min().z(), 0.0f, 1e-6f);
  EXPECT_NEAR(b.max().z(), 1.2f, 1e-6f);
  TriangleMesh flat;
  flat.vertices = {{0, 0, 0}, {1, 0, 0}, {0, 1, 0}};
  flat.triangles = {{0, 1, 2}};
  EXPECT_FALSE(FitToBox(Eigen::Vector3f(1, 1, 1), &flat).ok());
}

TEST(MeshTest, ClusteringMergesCloseVerticesAndDropsCollapsedTriangles) {
  TriangleMesh m;
  m.AddCylinder(Eigen::Vector3f::Zero(), 1.0f, 1.0f, 256);  // rim vertices 2.5 cm apart
  const TriangleMesh s = SimplifyByClustering(m, 0.1f);
  EXPECT_LT(s.triangles.size(), m.triangles.size() / 3);
  EXPECT_GT(s.triangles.size(), 50u);
  const Eigen::AlignedBox3f before = MeshBounds(m), after = MeshBounds(s);
  EXPECT_LT((before.sizes() - after.sizes()).cwiseAbs().maxCoeff(), 0.1f);
  const TriangleMesh again = SimplifyByClustering(m, 0.1f);
  ASSERT_EQ(again.vertices.size(), s.vertices.size());
  for (size_t i = 0; i < s.vertices.size(); ++i) EXPECT_EQ(again.vertices[i], s.vertices[i]);
}

TEST(MeshTest, PlyRoundTripIsExactAndBytesAreStable) {
  TriangleMesh m;
  m.AddCylinder(Eigen::Vector3f(0.1f, 0.2f, 0.3f), 0.5f, 1.5f, 10);
  const std::string a = TempPath("a.ply"), b = TempPath("b.ply");
  ASSERT_TRUE(WritePlyMesh(a, m, {"test"}).ok());
  ASSERT_TRUE(WritePlyMesh(b, m, {"test"}).ok());
  EXPECT_EQ(core::ReadFile(a).value_or(""), core::ReadFile(b).value_or(""));
  absl::StatusOr<TriangleMesh> back = ReadPlyMesh(a);
  ASSERT_TRUE(back.ok()) << back.status();
  ASSERT_EQ(back->vertices.size(), m.vertices.size());
  ASSERT_EQ(back->triangles.size(), m.triangles.size());
  for (size_t i = 0; i < m.vertices.size(); ++i) EXPECT_EQ(back->vertices[i], m.vertices[i]);
  for (size_t i = 0; i < m.triangles.size(); ++i) EXPECT_EQ(back->triangles[i], m.triangles[i]);
  std::remove(a.c_str());
  std::remove(b.c_str());
}

// An empty mesh is refused whatever its format (ASCII is read as the upload path reads it).
TEST(MeshTest, ReadPlyRejectsEmptyMeshesAndMissingFiles) {
  const std::string path = TempPath("ascii.ply");
  std::ofstream(path) << "ply\nformat ascii 1.0\nelement vertex 0\nproperty float x\n"
                         "property float y\nproperty float z\nelement face 0\n"
                         "property list uchar int vertex_indices\nend_header\n";
  EXPECT_EQ(ReadPlyMesh(path).status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(ReadPlyMesh(path + ".missing").status().code(), absl::StatusCode::kNotFound);
  std::remove(path.c_str());
}

// A header claiming more than the file holds is refused before anything is allocated (before,
// `element vertex 100000000000` asked for 1.2 TB: std::bad_alloc, an abort).
TEST(MeshTest, ReadPlyRefusesCountsTheFileCannotHold) {
  const std::string path = TempPath("claims.ply");
  for (const char* counts : {"element vertex 100000000000\nproperty float x\nproperty float y\n"
                             "property float z\nelement face 0\n",
                             "element vertex 1\nproperty float x\nproperty float y\n"
                             "property float z\nelement face 4000000000\n"}) {
    std::ofstream(path, std::ios::binary | std::ios::trunc)
        << "ply\nformat binary_little_endian 1.0\n"
        << counts << "property list uchar int vertex_indices\nend_header\n"
        << std::string(12, '\0');
    const absl::Status status = ReadPlyMesh(path).status();
    EXPECT_EQ(status.code(), absl::StatusCode::kInvalidArgument) << counts;
    EXPECT_NE(status.message().find("bytes follow it"), std::string::npos) << status;
  }
  std::remove(path.c_str());
}

TEST(MeshTest, VrmlStartsWithTheVrml2Header) {
  TriangleMesh m;
  m.AddBox(Eigen::Vector3f::Zero(), Eigen::Vector3f::Ones());
  const std::string path = TempPath("box.wrl");
  ASSERT_TRUE(WriteVrmlMesh(path, m, Eigen::Vector3f(1, 0, 0), {"box"}).ok());
  const std::string text = core::ReadFile(path).value_or("");
  EXPECT_EQ(text.rfind("#VRML V2.0 utf8\n", 0), 0u);
  EXPECT_NE(text.find("IndexedFaceSet"), std::string::npos);
  EXPECT_NE(text.find("1.000 1.000 1.000"), std::string::npos);
  std::remove(path.c_str());
}

}  // namespace
}  // namespace hybridmap::sim
