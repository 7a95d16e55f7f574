# Files of a recorded run: scans (PCD/PLY via PCL's io), TUM trajectories, extrinsics.
# PCL stays private: nothing of it appears in io/scan_io.h.
find_package(PCL 1.13 REQUIRED COMPONENTS common io)

add_library(hybridmap_io STATIC scan_io.cc)
target_include_directories(hybridmap_io PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(hybridmap_io
  PUBLIC hybridmap_core absl::status absl::statusor
  PRIVATE ${PCL_LIBRARIES} absl::strings absl::str_format)
target_include_directories(hybridmap_io SYSTEM PRIVATE ${PCL_INCLUDE_DIRS})
target_compile_definitions(hybridmap_io PRIVATE ${PCL_DEFINITIONS})
hybridmap_set_warnings(hybridmap_io)

if(HYBRIDMAP_BUILD_TESTS)
  hybridmap_add_test(NAME io_test SOURCES scan_io_test.cc LIBS hybridmap_io)
endif()
