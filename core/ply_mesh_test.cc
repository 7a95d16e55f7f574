#include "core/ply_mesh.h"

#include <gtest/gtest.h>

#include <cstdint>
#include <cstring>
#include <string>

namespace hybridmap::core {
namespace {

// A binary little-endian PLY of `vertices` float x y z vertices and `faces` triangles, with the
// header's counts as given (they may lie).
std::string BinaryPly(int64_t declared_vertices, int64_t declared_faces, int vertices, int faces) {
  std::string ply =
      "ply\nformat binary_little_endian 1.0\nelement vertex " + std::to_string(declared_vertices) +
      "\nproperty float x\nproperty float y\nproperty float z\nelement face " +
      std::to_string(declared_faces) + "\nproperty list uchar int vertex_indices\nend_header\n";
  for (int i = 0; i < vertices; ++i) {
    const float xyz[3] = {0.5f * static_cast<float>(i), 1.0f, -2.0f};
    ply.append(reinterpret_cast<const char*>(xyz), sizeof(xyz));
  }
  for (int f = 0; f < faces; ++f) {
    ply.push_back(3);
    const int32_t idx[3] = {0, (f + 1) % vertices, (f + 2) % vertices};
    ply.append(reinterpret_cast<const char*>(idx), sizeof(idx));
  }
  return ply;
}

TEST(PlyMeshTest, BinaryMeshIsReadExactly) {
  absl::StatusOr<TriangleMesh> mesh = ParsePlyMesh(BinaryPly(4, 2, 4, 2), 100, 100);
  ASSERT_TRUE(mesh.ok()) << mesh.status();
  ASSERT_EQ(mesh->vertices.size(), 4u);
  ASSERT_EQ(mesh->triangles.size(), 2u);
  EXPECT_EQ(mesh->vertices[3], Eigen::Vector3f(1.5f, 1.0f, -2.0f));
  EXPECT_EQ(mesh->triangles[1], Eigen::Vector3i(0, 2, 3));
}

// Counts the bytes cannot hold are refused before anything is allocated (a 150-byte file once
// declared 10^11 vertices: 1.2 TB asked for, std::bad_alloc, an abort), whatever the limits.
TEST(PlyMeshTest, CountsTheBytesCannotHoldAreRefusedBeforeTheLimits) {
  for (const auto& [vertices, faces] :
       {std::pair<int64_t, int64_t>{100'000'000'000, 1}, {4, 4'000'000'000}, {5, 2}, {4, 3}}) {
    const absl::Status status =
        ParsePlyMesh(BinaryPly(vertices, faces, 4, 2), UINT32_MAX, UINT32_MAX).status();
    EXPECT_EQ(status.code(), absl::StatusCode::kInvalidArgument) << vertices << " " << faces;
    EXPECT_NE(status.message().find("bytes follow it"), std::string::npos) << status;
  }
  // A truthful header over the limit is RESOURCE_EXHAUSTED, naming the counts.
  const absl::Status over = ParsePlyMesh(BinaryPly(4, 2, 4, 2), 3, 100).status();
  EXPECT_EQ(over.code(), absl::StatusCode::kResourceExhausted) << over;
  EXPECT_NE(over.message().find("4 vertices"), std::string::npos) << over;
}

TEST(PlyMeshTest, EmptyMeshesAndOtherFormatsAreRefused) {
  EXPECT_EQ(ParsePlyMesh(BinaryPly(0, 0, 0, 0), 100, 100).status().code(),
            absl::StatusCode::kInvalidArgument);
  std::string big_endian = BinaryPly(4, 2, 4, 2);
  big_endian.replace(big_endian.find("binary_little_endian"), 20, "binary_big_endian");
  const absl::Status status = ParsePlyMesh(big_endian, 100, 100).status();
  EXPECT_EQ(status.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(status.message().find("binary_big_endian"), std::string::npos) << status;
}

}  // namespace
}  // namespace hybridmap::core
