#include "engine/occupancy_grid.h"

#include <cmath>

#include "gtest/gtest.h"

namespace hybridmap::engine {
namespace {

// A square room 4 m x 4 m (walls at x, y = 0 and 4, 1 cm point spacing, z 0..2 m) in a 6 m grid
// starting at (-1, -1); the sensor stands at (1.3, 2.1).
class RoomGridTest : public ::testing::Test {
 protected:
  void SetUp() override {
    spec_.origin_x = -1.0;
    spec_.origin_y = -1.0;
    spec_.resolution_m = 0.1;
    spec_.width = 60;
    spec_.height = 60;
    spec_.min_z = 0.1;
    spec_.max_z = 1.5;
    spec_.max_range_m = 10.0;
  }
  void AddRoom(OccupancyGridBuilder* grid) {
    for (int i = 0; i <= 400; ++i) {
      const float s = 0.01f * static_cast<float>(i);
      for (float z = 0.0f; z <= 2.0f; z += 0.25f) {
        grid->AddPoint({s, 0.02f, z});
        grid->AddPoint({s, 3.98f, z});
        grid->AddPoint({0.02f, s, z});
        grid->AddPoint({3.98f, s, z});
      }
      grid->AddPoint({s, 2.0f, 0.0f});  // floor points: below the band, not obstacles
    }
  }
  int8_t At(const OccupancyGridBuilder& grid, double x, double y) const {
    const int cx = static_cast<int>(std::floor((x - spec_.origin_x) / spec_.resolution_m));
    const int cy = static_cast<int>(std::floor((y - spec_.origin_y) / spec_.resolution_m));
    return grid.cells()[static_cast<size_t>(cy * spec_.width + cx)];
  }
  GridSpec spec_;
};

TEST_F(RoomGridTest, WallsOccupiedInsideFreeOutsideUnknown) {
  OccupancyGridBuilder grid(spec_);
  AddRoom(&grid);
  grid.CastFrom({1.3, 2.1, 0.5});
  // Walls: 4 sides of 40 cells, the corners shared.
  EXPECT_EQ(grid.occupied(), 4u * 41u - 4u);
  EXPECT_EQ(At(grid, 0.05, 1.0), kCellOccupied);
  EXPECT_EQ(At(grid, 3.95, 3.0), kCellOccupied);
  EXPECT_EQ(At(grid, 2.0, 2.0), kCellFree);  // floor points do not block
  EXPECT_EQ(At(grid, 0.3, 0.3), kCellFree);
  EXPECT_EQ(At(grid, 3.7, 3.7), kCellFree);
  EXPECT_EQ(At(grid, -0.5, 2.0), kCellUnknown);  // behind a wall
  EXPECT_EQ(At(grid, 4.5, 4.5), kCellUnknown);
  // Every interior cell (38 x 38) is free: the room is seen whole from one position.
  EXPECT_EQ(grid.free(), 38u * 38u);
}

TEST_F(RoomGridTest, RaysThatMeetNothingInRangeMarkNothing) {
  spec_.max_range_m = 1.0;  // the walls are beyond 1 m in most directions
  OccupancyGridBuilder grid(spec_);
  AddRoom(&grid);
  grid.CastFrom({2.0, 2.0, 0.5});
  EXPECT_EQ(grid.free(), 0u);
  EXPECT_EQ(At(grid, 2.0, 2.0), kCellUnknown);
  // A sensor outside the grid casts nothing.
  OccupancyGridBuilder outside(spec_);
  AddRoom(&outside);
  outside.CastFrom({50.0, 50.0, 0.5});
  EXPECT_EQ(outside.free(), 0u);
}

TEST_F(RoomGridTest, RayWorkBoundCoversWhatACastVisits) {
  OccupancyGridBuilder grid(spec_);
  EXPECT_TRUE(grid.Contains(-0.99, -0.99));
  EXPECT_TRUE(grid.Contains(4.99, 4.99));
  EXPECT_FALSE(grid.Contains(5.01, 0.0));
  EXPECT_FALSE(grid.Contains(0.0, -1.01));
  // 2π / (0.1 / 10) rays, each at most min(10 m / 0.1 m, 60 + 60) + 1 cells.
  EXPECT_DOUBLE_EQ(grid.RayCellsPerPosition(), 629.0 * 101.0);
}

}  // namespace
}  // namespace hybridmap::engine
