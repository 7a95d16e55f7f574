#include "core/data_dirs.h"

#include <gtest/gtest.h>
#include <stdlib.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <string>

namespace hybridmap::core {
namespace {

namespace fs = std::filesystem;

class DataDirsTest : public ::testing::Test {
 protected:
  void SetUp() override {
    unsetenv(kDataDirEnvVar);
    root_ = fs::temp_directory_path() / ("data_dirs_test_" + std::to_string(getpid()));
    fs::create_directories(root_ / "models");
    fs::create_directories(root_ / "sim/scenes");
  }
  void TearDown() override {
    unsetenv(kDataDirEnvVar);
    fs::remove_all(root_);
  }
  fs::path root_;
};

TEST_F(DataDirsTest, TheBuildTreeFindsTheSourceTreesLibraryAndScenes) {
  // This test runs from the build tree: the source tree's models/ and sim/scenes/ are found.
  const std::string models = FindModelsDir();
  ASSERT_FALSE(models.empty());
  EXPECT_TRUE(fs::is_regular_file(fs::path(models) / "library.json")) << models;
  EXPECT_EQ(fs::path(models).filename(), "models");
  const std::string scenes = FindScenesDir();
  ASSERT_FALSE(scenes.empty());
  EXPECT_TRUE(fs::is_regular_file(fs::path(scenes) / "lab.json")) << scenes;
}

TEST_F(DataDirsTest, TheEnvironmentWinsOnlyWhenItHoldsTheData) {
  setenv(kDataDirEnvVar, root_.c_str(), 1);
  const std::string source_models = (fs::path(FindModelsDir())).string();
  EXPECT_NE(source_models, (root_ / "models").string()) << "no library.json there yet";
  std::ofstream(root_ / "models/library.json") << "{\"models\": []}\n";
  std::ofstream(root_ / "sim/scenes/lab.json") << "{}\n";
  EXPECT_EQ(FindModelsDir(), (root_ / "models").string());
  EXPECT_EQ(FindScenesDir(), (root_ / "sim/scenes").string());
  EXPECT_EQ(ModelsDirCandidates().front(), (root_ / "models").string());
}

TEST_F(DataDirsTest, TheInstallDataDirIsTheLastCandidate) {
  const std::vector<std::string> models = ModelsDirCandidates();
  ASSERT_GE(models.size(), 2u);
  EXPECT_NE(models.back().find("share/hybridmap/models"), std::string::npos) << models.back();
  const std::vector<std::string> scenes = ScenesDirCandidates();
  EXPECT_NE(scenes.back().find("share/hybridmap/sim/scenes"), std::string::npos) << scenes.back();
}

}  // namespace
}  // namespace hybridmap::core
