#include "sim/model_library.h"

#include <gtest/gtest.h>

#include <filesystem>
#include <set>

#include "core/file_io.h"
#include "sim/furniture_catalog.h"

namespace hybridmap::sim {
namespace {

namespace fs = std::filesystem;

const char kModelsDir[] = HYBRIDMAP_MODELS_DIR;

TEST(ModelLibraryTest, CommittedLibraryHasTheModelsTheIssueAsksFor) {
  absl::StatusOr<std::vector<ModelInfo>> index = ReadLibraryIndex(kModelsDir);
  ASSERT_TRUE(index.ok()) << index.status();
  int library = 0, distractors = 0;
  std::set<std::string> classes, ids;
  for (const ModelInfo& m : *index) {
    EXPECT_TRUE(ids.insert(m.id).second) << "duplicate id " << m.id;
    (m.in_library ? library : distractors)++;
    if (m.in_library) classes.insert(m.class_name);
  }
  EXPECT_GE(library, 17);  // >= 15 catalog objects + pillar + mobile robot
  EXPECT_GE(distractors, 5);
  for (const char* c : {"desk", "table", "chair", "bookcase", "cupboard", "cabinet", "locker",
                        "dustbin", "workbench", "shelf", "pillar", "robot"}) {
    EXPECT_TRUE(classes.count(c)) << "no library model of class " << c;
  }
}

TEST(ModelLibraryTest, EveryModelBoundingBoxMatchesItsDimensionsWithinOnePercent) {
  absl::StatusOr<std::vector<ModelInfo>> index = ReadLibraryIndex(kModelsDir);
  ASSERT_TRUE(index.ok()) << index.status();
  absl::StatusOr<std::unique_ptr<FurnitureCatalog>> catalog =
      FurnitureCatalog::Open(kDefaultCatalogPath);
  for (const ModelInfo& info : *index) {
    absl::StatusOr<Model> model = LoadModel(kModelsDir, info.id);
    ASSERT_TRUE(model.ok()) << model.status();
    EXPECT_GT(model->mesh.triangles.size(), 10u) << info.id;
    // Simplification stops early rather than lose a part, so the budget is soft.
    const size_t soft_budget =
        static_cast<size_t>(kMaxTrianglesPerModel) * (info.in_library ? 2 : 4);
    EXPECT_LE(model->mesh.triangles.size(), soft_budget) << info.id;
    Eigen::Vector3f expected = info.size_m;
    if (catalog.ok() && info.source != "procedural") {  // the catalog's own numbers, in cm
      const std::string key = info.source.substr(info.source.find('#') + 1);
      absl::StatusOr<CatalogEntry> entry = (*catalog)->Find(key);
      ASSERT_TRUE(entry.ok()) << entry.status();
      expected = entry->size_cm / 100.0f;
    }
    const Eigen::AlignedBox3f box = MeshBounds(model->mesh);
    for (int k = 0; k < 3; ++k) {
      EXPECT_NEAR(box.sizes()[k], expected[k], 0.01f * expected[k]) << info.id << " axis " << k;
    }
    // Model frame: centred in x/y, standing on z = 0.
    EXPECT_NEAR(box.center().x(), 0.0f, 0.005f * expected.x()) << info.id;
    EXPECT_NEAR(box.center().y(), 0.0f, 0.005f * expected.y()) << info.id;
    EXPECT_NEAR(box.min().z(), 0.0f, 1e-4f) << info.id;
  }
}

TEST(ModelLibraryTest, RebuildFromTheCatalogIsByteForByteTheCommittedLibrary) {
  if (!fs::exists(kDefaultCatalogPath)) GTEST_SKIP() << "sweethome3d-furniture not installed";
  const fs::path out = fs::temp_directory_path() / "hybridmap_sim_library_rebuild";
  fs::remove_all(out);
  absl::StatusOr<std::vector<ModelInfo>> built = BuildLibrary({kDefaultCatalogPath, out.string()});
  ASSERT_TRUE(built.ok()) << built.status();
  int compared = 0;
  for (const auto& file : fs::recursive_directory_iterator(out)) {
    if (!file.is_regular_file()) continue;
    const fs::path rel = fs::relative(file.path(), out);
    EXPECT_EQ(core::ReadFile(fs::path(file.path()).string()).value_or(""),
              core::ReadFile(fs::path(fs::path(kModelsDir) / rel).string()).value_or(""))
        << rel;
    ++compared;
  }
  EXPECT_EQ(compared, 1 + 3 * static_cast<int>(built->size()));
  fs::remove_all(out);
}

TEST(ModelLibraryTest, MissingCatalogAndModelAreClearErrors) {
  EXPECT_EQ(FurnitureCatalog::Open("/nonexistent.sh3f").status().code(),
            absl::StatusCode::kNotFound);
  absl::StatusOr<Model> m = LoadModel(kModelsDir, "no_such_model");
  EXPECT_EQ(m.status().code(), absl::StatusCode::kNotFound);
  EXPECT_NE(m.status().message().find("no_such_model"), std::string::npos);
}

}  // namespace
}  // namespace hybridmap::sim
