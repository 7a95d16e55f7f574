#include "core/hybrid_codec.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <map>
#include <random>

#include "core/draco_codec.h"
#include "core/testing/hybrid_fixture.h"

namespace hybridmap::core {
namespace {

using testing::MakeBox;
using testing::MakeTestHybridMap;

double MaxExtent(const std::vector<Eigen::Vector3f>& pts) {
  Eigen::Vector3f lo = pts[0], hi = pts[0];
  for (const auto& p : pts) {
    lo = lo.cwiseMin(p);
    hi = hi.cwiseMax(p);
  }
  return (hi - lo).maxCoeff();
}

// Every decoded point has a distinct original within `bound` (per axis); brute force.
void ExpectSameSetWithin(const std::vector<Eigen::Vector3f>& original,
                         const std::vector<Eigen::Vector3f>& decoded, double bound) {
  ASSERT_EQ(decoded.size(), original.size());
  std::vector<bool> used(original.size(), false);
  double worst = 0.0;
  for (const Eigen::Vector3f& d : decoded) {
    double best = 1e9;
    size_t best_j = 0;
    for (size_t j = 0; j < original.size(); ++j) {
      if (used[j]) continue;
      const double e = (original[j] - d).cast<double>().cwiseAbs().maxCoeff();
      if (e < best) {
        best = e;
        best_j = j;
      }
    }
    ASSERT_LE(best, bound) << "decoded " << d.transpose() << " has no original within bound";
    used[best_j] = true;
    worst = std::max(worst, best);
  }
  EXPECT_GT(worst, 0.0) << "Draco quantisation should move some point";
}

HybridMap DecodeAll(const std::vector<HybridTile>& tiles) {
  HybridMap out;
  for (const HybridTile& t : tiles) {
    for (const HybridTilePart& p : t.parts) {
      absl::StatusOr<Layer> layer = InspectHybridPayload(p.payload, {});
      EXPECT_TRUE(layer.ok()) << layer.status();
      EXPECT_EQ(*layer, t.key.layer);
      const absl::Status s = DecodeHybridPayload(p.payload, {}, &out);
      EXPECT_TRUE(s.ok()) << s;
    }
  }
  return out;
}

TEST(HybridCodecTest, RoundTripAcrossTiles) {
  const HybridMap map = MakeTestHybridMap();
  HybridEncodeOptions options;
  options.tile_edge_m = 4.0;  // the 10 m walls span three tiles
  absl::StatusOr<std::vector<HybridTile>> tiles = EncodeHybridTiles(map, options);
  ASSERT_TRUE(tiles.ok()) << tiles.status();
  std::map<Layer, int> per_layer;
  for (const HybridTile& t : *tiles) {
    EXPECT_EQ(t.key.lod, 0);
    ++per_layer[t.key.layer];
  }
  EXPECT_GE(per_layer[Layer::kStructure], 3) << "planes must be cut into fragments per tile";
  EXPECT_EQ(per_layer[Layer::kObjects], 2);  // the two objects are in different tiles
  EXPECT_EQ(per_layer[Layer::kMeshes], 1);
  EXPECT_EQ(per_layer[Layer::kClusters], 3);

  const HybridMap back = DecodeAll(*tiles);
  ASSERT_EQ(back.planes.size(), map.planes.size());
  for (const StructurePlane& want : map.planes) {
    auto it = std::find_if(back.planes.begin(), back.planes.end(),
                           [&](const StructurePlane& p) { return p.id == want.id; });
    ASSERT_NE(it, back.planes.end());
    EXPECT_EQ(it->kind, want.kind);
    EXPECT_EQ(it->coefficients, want.coefficients);  // exact
    EXPECT_EQ(it->outline, want.outline);            // exact
    // Each fragment is quantised over its own extent, at most one tile edge per axis.
    const double bound = DracoQuantizationBound(options.tile_edge_m, 14) + 1e-5;
    ExpectSameSetWithin(want.inliers, it->inliers, bound);
  }
  ASSERT_EQ(back.objects.size(), map.objects.size());
  for (const ObjectInstance& want : map.objects) {
    auto it = std::find_if(back.objects.begin(), back.objects.end(),
                           [&](const ObjectInstance& o) { return o.id == want.id; });
    ASSERT_NE(it, back.objects.end());
    EXPECT_EQ(it->model_id, want.model_id);
    EXPECT_EQ(it->class_name, want.class_name);
    EXPECT_EQ(it->pose.translation, want.pose.translation);
    EXPECT_EQ(it->pose.rotation.coeffs(), want.pose.rotation.coeffs());
    EXPECT_EQ(it->size, want.size);
    EXPECT_EQ(it->confidence, want.confidence);
    EXPECT_EQ(it->bbox_min, want.bbox_min);
    EXPECT_EQ(it->bbox_max, want.bbox_max);
    EXPECT_EQ(it->cluster_id, want.cluster_id);
    EXPECT_EQ(it->fitness_rmse_m, want.fitness_rmse_m);
  }
  ASSERT_EQ(back.clusters.size(), map.clusters.size());
  for (const Cluster& want : map.clusters) {
    auto it = std::find_if(back.clusters.begin(), back.clusters.end(),
                           [&](const Cluster& c) { return c.id == want.id; });
    ASSERT_NE(it, back.clusters.end());
    ExpectSameSetWithin(want.points, it->points,
                        DracoQuantizationBound(MaxExtent(want.points), 14) + 1e-5);
  }
}

// Triangles as sets of corner positions: each decoded triangle matches a distinct original one
// with every corner within the bound, in the same cyclic order (orientation kept).
TEST(HybridCodecTest, MeshRoundTripKeepsTrianglesAndOrientation) {
  const TriangleMesh mesh =
      MakeBox(42, 7, Eigen::Vector3f(1.0f, 2.0f, 0.0f), Eigen::Vector3f(1.6f, 2.5f, 0.8f));
  HybridEncodeOptions options;
  absl::StatusOr<std::string> payload = EncodeMeshesPayload({mesh}, options);
  ASSERT_TRUE(payload.ok()) << payload.status();
  HybridMap back;
  ASSERT_TRUE(DecodeHybridPayload(*payload, {}, &back).ok());
  ASSERT_EQ(back.meshes.size(), 1u);
  const TriangleMesh& got = back.meshes[0];
  EXPECT_EQ(got.id, 42u);
  EXPECT_EQ(got.cluster_id, 7u);
  ASSERT_EQ(got.triangles.size(), mesh.triangles.size());
  EXPECT_EQ(got.vertices.size(), mesh.vertices.size());
  const double bound = DracoQuantizationBound(MaxExtent(mesh.vertices), 14) + 1e-5;
  std::vector<bool> used(mesh.triangles.size(), false);
  for (const Eigen::Vector3i& t : got.triangles) {
    bool found = false;
    for (size_t j = 0; j < mesh.triangles.size() && !found; ++j) {
      if (used[j]) continue;
      for (int rot = 0; rot < 3 && !found; ++rot) {
        bool all = true;
        for (int k = 0; k < 3; ++k) {
          const Eigen::Vector3f a = got.vertices[t[k]];
          const Eigen::Vector3f b = mesh.vertices[mesh.triangles[j][(k + rot) % 3]];
          all = all && (a - b).cast<double>().cwiseAbs().maxCoeff() <= bound;
        }
        if (all) found = used[j] = true;
      }
    }
    ASSERT_TRUE(found) << "decoded triangle " << t.transpose() << " matches no original";
  }
}

// A part's point_count is what a reader decodes (issue 22: a mesh part claimed 333 vertices and
// decoded 526): also for a mesh whose vertices Draco splits, here a non-manifold fin (three
// triangles on one edge).
TEST(HybridCodecTest, MeshPartsCountTheVerticesTheyDecodeTo) {
  TriangleMesh fin;
  fin.id = 1;
  fin.vertices = {{1.0f, 1.0f, 0.0f},
                  {1.0f, 1.0f, 1.0f},
                  {1.5f, 1.0f, 0.5f},
                  {1.0f, 1.5f, 0.5f},
                  {0.5f, 0.6f, 0.5f}};
  fin.triangles = {{0, 1, 2}, {1, 0, 3}, {0, 1, 4}};
  HybridMap map;
  map.meshes = {
      fin, MakeBox(2, 0, Eigen::Vector3f(1.0f, 2.0f, 0.0f), Eigen::Vector3f(1.6f, 2.5f, 0.8f))};
  auto tiles = EncodeHybridTiles(map, HybridEncodeOptions{});
  ASSERT_TRUE(tiles.ok()) << tiles.status();
  size_t decoded_total = 0, claimed_before = 0;
  for (const HybridTile& tile : *tiles) {
    for (const HybridTilePart& part : tile.parts) {
      HybridMap back;
      ASSERT_TRUE(DecodeHybridPayload(part.payload, {}, &back).ok());
      size_t decoded = 0;
      for (const TriangleMesh& m : back.meshes) decoded += m.vertices.size();
      EXPECT_EQ(part.point_count, decoded) << tile.key.ToString();
      decoded_total += decoded;
    }
  }
  for (const TriangleMesh& m : map.meshes) claimed_before += m.vertices.size();
  // The fin makes the input's vertex count (what parts claimed before) differ from the decoded.
  EXPECT_NE(decoded_total, claimed_before);
}

TEST(HybridCodecTest, ManyRecordsAreSplitIntoParts) {
  HybridMap map;
  std::mt19937 rng(3);
  std::uniform_real_distribution<float> u(0.1f, 3.9f);
  for (uint64_t i = 0; i < 40; ++i) {
    Cluster c;
    c.id = i + 1;
    for (int k = 0; k < 2000; ++k) c.points.emplace_back(u(rng), u(rng), u(rng));
    map.clusters.push_back(std::move(c));
  }
  HybridEncodeOptions options;
  options.target_part_bytes = 16 * 1024;
  auto tiles = EncodeHybridTiles(map, options);
  ASSERT_TRUE(tiles.ok()) << tiles.status();
  ASSERT_EQ(tiles->size(), 1u);
  EXPECT_GT((*tiles)[0].parts.size(), 2u);
  uint64_t points = 0;
  for (const auto& p : (*tiles)[0].parts) points += p.point_count;
  EXPECT_EQ(points, 40u * 2000u);
  EXPECT_EQ(DecodeAll(*tiles).clusters.size(), 40u);
}

TEST(HybridCodecTest, TruncatedAndCorruptPayloadsAreRefused) {
  const HybridMap map = MakeTestHybridMap();
  std::vector<std::string> payloads;
  payloads.push_back(*EncodeStructurePayload(map.planes, {}));
  payloads.push_back(*EncodeObjectsPayload(map.objects));
  payloads.push_back(*EncodeMeshesPayload(map.meshes, {}));
  payloads.push_back(*EncodeClustersPayload(map.clusters, {}));
  for (const std::string& full : payloads) {
    // Every strict prefix is refused with a message, never a crash, and leaves the map untouched.
    for (size_t n = 0; n < full.size(); n += std::max<size_t>(1, full.size() / 97)) {
      HybridMap out = map;
      const absl::Status s = DecodeHybridPayload(absl::string_view(full).substr(0, n), {}, &out);
      ASSERT_FALSE(s.ok()) << "prefix of " << n << " bytes accepted";
      EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument) << s;
      EXPECT_EQ(out.planes.size(), map.planes.size());
      EXPECT_EQ(out.objects.size(), map.objects.size());
    }
  }
  // Truncating the body while fixing the length field still fails inside a record.
  std::string objects = payloads[1];
  objects.resize(objects.size() - 5);
  const uint32_t body = static_cast<uint32_t>(objects.size() - kHybridHeaderBytes);
  std::memcpy(&objects[12], &body, 4);
  HybridMap out;
  absl::Status s = DecodeHybridPayload(objects, {}, &out);
  EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(s.message().find("truncated"), std::string::npos) << s;

  std::string bad = payloads[0];
  bad[0] = 'X';
  s = DecodeHybridPayload(bad, {}, &out);
  EXPECT_NE(s.message().find("magic"), std::string::npos) << s;
  bad = payloads[0];
  bad[4] = 9;  // format version
  s = DecodeHybridPayload(bad, {}, &out);
  EXPECT_NE(s.message().find("format version 9"), std::string::npos) << s;
  bad = payloads[0];
  bad[5] = 0;  // the points layer
  EXPECT_EQ(DecodeHybridPayload(bad, {}, &out).code(), absl::StatusCode::kInvalidArgument);
  bad = payloads[2];
  bad += "xx";
  EXPECT_EQ(DecodeHybridPayload(bad, {}, &out).code(), absl::StatusCode::kInvalidArgument);
  HybridDecodeLimits tight;
  tight.max_records = 1;
  EXPECT_EQ(DecodeHybridPayload(payloads[3], tight, &out).code(),
            absl::StatusCode::kResourceExhausted);
  // A flipped byte inside the Draco mesh blob: refused or decoded, never a crash.
  for (size_t i = kHybridHeaderBytes + 20; i < payloads[2].size(); i += 7) {
    std::string flipped = payloads[2];
    flipped[i] = static_cast<char>(flipped[i] ^ 0x5a);
    HybridMap any;
    (void)DecodeHybridPayload(flipped, {}, &any);
  }
  EXPECT_TRUE(out.planes.empty());
}

TEST(HybridCodecTest, DuplicatesAndBadRecordsAreRefused) {
  HybridMap map = MakeTestHybridMap();
  HybridMap dup = map;
  dup.objects.push_back(dup.objects[0]);
  EXPECT_EQ(EncodeHybridTiles(dup, {}).status().code(), absl::StatusCode::kInvalidArgument);
  // Decoding the same objects twice into one map is refused, the map keeps its first copy.
  const std::string objects = *EncodeObjectsPayload(map.objects);
  HybridMap out;
  ASSERT_TRUE(DecodeHybridPayload(objects, {}, &out).ok());
  EXPECT_EQ(DecodeHybridPayload(objects, {}, &out).code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(out.objects.size(), map.objects.size());

  HybridMap bad = map;
  bad.meshes[0].triangles[0][1] = 999;
  auto s = EncodeHybridTiles(bad, {}).status();
  EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(s.message().find("out of"), std::string::npos) << s;
  bad = map;
  bad.planes[0].inliers[3].x() = std::nanf("");
  EXPECT_EQ(EncodeHybridTiles(bad, {}).status().code(), absl::StatusCode::kInvalidArgument);
  bad = map;
  bad.objects[0].pose.rotation.coeffs() << 0, 0, 0, 2;
  EXPECT_EQ(EncodeHybridTiles(bad, {}).status().code(), absl::StatusCode::kInvalidArgument);
  HybridEncodeOptions zero;
  zero.tile_edge_m = 0;
  EXPECT_EQ(EncodeHybridTiles(map, zero).status().code(), absl::StatusCode::kInvalidArgument);

  // Fragments of one plane that disagree on the coefficients are refused.
  std::vector<StructurePlane> a = {map.planes[0]};
  std::vector<StructurePlane> b = {map.planes[0]};
  b[0].coefficients[3] += 0.01;
  HybridMap merged;
  ASSERT_TRUE(DecodeHybridPayload(*EncodeStructurePayload(a, {}), {}, &merged).ok());
  EXPECT_EQ(DecodeHybridPayload(*EncodeStructurePayload(b, {}), {}, &merged).code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(merged.planes[0].inliers.size(), map.planes[0].inliers.size());
}

}  // namespace
}  // namespace hybridmap::core
