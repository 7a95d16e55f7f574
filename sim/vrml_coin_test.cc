// The library's VRML files read by an independent VRML97 reader (Coin3D), when it is installed:
// every file parses, holds the mesh's triangle count, and has the catalog dimensions.
#include <Inventor/SoDB.h>
#include <Inventor/SoInput.h>
#include <Inventor/SoPrimitiveVertex.h>
#include <Inventor/actions/SoCallbackAction.h>
#include <Inventor/actions/SoGetBoundingBoxAction.h>
#include <Inventor/nodes/SoSeparator.h>
#include <gtest/gtest.h>

#include <filesystem>

#include "sim/model_library.h"

namespace hybridmap::sim {
namespace {

namespace fs = std::filesystem;

void CountTriangle(void* count, SoCallbackAction*, const SoPrimitiveVertex*,
                   const SoPrimitiveVertex*, const SoPrimitiveVertex*) {
  ++*static_cast<size_t*>(count);
}

TEST(VrmlCoinTest, EveryModelReadsBackWithItsTrianglesAndSize) {
  SoDB::init();
  absl::StatusOr<std::vector<ModelInfo>> index = ReadLibraryIndex(HYBRIDMAP_MODELS_DIR);
  ASSERT_TRUE(index.ok()) << index.status();
  for (const ModelInfo& info : *index) {
    const fs::path dir = info.in_library ? fs::path(HYBRIDMAP_MODELS_DIR)
                                         : fs::path(HYBRIDMAP_MODELS_DIR) / "distractors";
    const std::string path = (dir / (info.id + ".wrl")).string();
    SoInput in;
    ASSERT_TRUE(in.openFile(path.c_str())) << path;
    ASSERT_TRUE(in.isFileVRML2()) << path;
    SoSeparator* root = SoDB::readAll(&in);
    ASSERT_NE(root, nullptr) << path;
    root->ref();
    size_t triangles = 0;
    SoCallbackAction triangles_action;
    triangles_action.addTriangleCallback(SoNode::getClassTypeId(), CountTriangle, &triangles);
    triangles_action.apply(root);
    absl::StatusOr<Model> model = LoadModel(HYBRIDMAP_MODELS_DIR, info.id);
    ASSERT_TRUE(model.ok());
    EXPECT_EQ(triangles, model->mesh.triangles.size()) << info.id;
    SoGetBoundingBoxAction bbox_action(SbViewportRegion(640, 480));
    bbox_action.apply(root);
    float w = 0, d = 0, h = 0;
    bbox_action.getBoundingBox().getSize(w, d, h);
    EXPECT_NEAR(w, info.size_m.x(), 0.01f * info.size_m.x()) << info.id;
    EXPECT_NEAR(d, info.size_m.y(), 0.01f * info.size_m.y()) << info.id;
    EXPECT_NEAR(h, info.size_m.z(), 0.01f * info.size_m.z()) << info.id;
    root->unref();
  }
}

}  // namespace
}  // namespace hybridmap::sim
