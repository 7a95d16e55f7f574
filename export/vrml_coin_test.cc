// The VRML scene read by an independent VRML97 reader (Coin3D): it parses, the inlined library
// models are found, and the triangles, points and bounding box are those of the hybrid map.
#include <Inventor/SoDB.h>
#include <Inventor/SoInput.h>
#include <Inventor/SoPrimitiveVertex.h>
#include <Inventor/VRMLnodes/SoVRMLInline.h>
#include <Inventor/actions/SoCallbackAction.h>
#include <Inventor/actions/SoGetBoundingBoxAction.h>
#include <Inventor/nodes/SoSeparator.h>
#include <gtest/gtest.h>

#include <filesystem>

#include "core/testing/hybrid_fixture.h"
#include "export/hybrid_export.h"

namespace hybridmap::exports {
namespace {

namespace fs = std::filesystem;

void CountTriangle(void* count, SoCallbackAction*, const SoPrimitiveVertex*,
                   const SoPrimitiveVertex*, const SoPrimitiveVertex*) {
  ++*static_cast<size_t*>(count);
}
void CountPoint(void* count, SoCallbackAction*, const SoPrimitiveVertex*) {
  ++*static_cast<size_t*>(count);
}

struct SceneCounts {
  size_t triangles = 0;
  size_t points = 0;
  SbBox3f box;
};

SceneCounts ReadScene(const std::string& path) {
  SceneCounts c;
  SoInput in;
  SoInput::addDirectoryFirst(fs::path(path).parent_path().c_str());
  EXPECT_TRUE(in.openFile(path.c_str())) << path;
  EXPECT_TRUE(in.isFileVRML2()) << path;
  SoSeparator* root = SoDB::readAll(&in);
  EXPECT_NE(root, nullptr) << path;
  if (root == nullptr) return c;
  root->ref();
  SoCallbackAction action;
  action.addTriangleCallback(SoNode::getClassTypeId(), CountTriangle, &c.triangles);
  action.addPointCallback(SoNode::getClassTypeId(), CountPoint, &c.points);
  action.apply(root);
  SoGetBoundingBoxAction bbox(SbViewportRegion(640, 480));
  bbox.apply(root);
  c.box = bbox.getBoundingBox();
  root->unref();
  SoInput::removeDirectory(fs::path(path).parent_path().c_str());
  return c;
}

TEST(ExportVrmlCoinTest, SceneParsesWithInlinedModelsPointsAndMeshes) {
  SoDB::init();
  SoVRMLInline::setReadAsSoFile(TRUE);  // read the inlined model files while parsing
  const fs::path dir = fs::temp_directory_path() / ("hybridmap_vrml_" + std::to_string(getpid()));
  fs::create_directories(dir);
  const core::HybridMap map = core::testing::MakeTestHybridMap();
  absl::StatusOr<ModelLibrary> lib = LoadModelLibrary(HYBRIDMAP_MODELS_DIR, {"chair", "desk"});
  ASSERT_TRUE(lib.ok()) << lib.status();
  ExportOptions options;
  options.map_name = "lab";
  const std::string path = (dir / "scene.wrl").string();
  absl::StatusOr<ExportResult> r = ExportHybridMap(map, *lib, ExportFormat::kVrml, path, options);
  ASSERT_TRUE(r.ok()) << r.status();
  EXPECT_EQ(r->files.size(), 3u);  // the scene and the two model files beside it
  EXPECT_TRUE(fs::exists(dir / "scene_models" / "chair.wrl"));

  const SceneCounts got = ReadScene(path);
  size_t inliers = 0;
  for (const auto& p : map.planes) inliers += p.inliers.size();
  EXPECT_EQ(got.points, inliers);
  EXPECT_EQ(got.triangles, lib->at("chair").mesh.triangles.size() +
                               lib->at("desk").mesh.triangles.size() + 12);
  float x0, y0, z0, x1, y1, z1;
  got.box.getBounds(x0, y0, z0, x1, y1, z1);
  EXPECT_NEAR(x0, 0.0f, 1e-3f);
  EXPECT_NEAR(x1, 10.0f, 1e-3f);
  EXPECT_NEAR(y1, 6.0f, 1e-3f);
  EXPECT_NEAR(z1, 3.0f, 1e-3f);

  // An object without a library model: its box, inlined as an IndexedFaceSet.
  core::HybridMap without = map;
  without.objects[0].model_id = "unknown";
  const std::string path2 = (dir / "boxes.wrl").string();
  r = ExportHybridMap(without, *lib, ExportFormat::kVrml, path2, options);
  ASSERT_TRUE(r.ok()) << r.status();
  EXPECT_EQ(ReadScene(path2).triangles, lib->at("desk").mesh.triangles.size() + 12 + 12);
  fs::remove_all(dir);
}

}  // namespace
}  // namespace hybridmap::exports
