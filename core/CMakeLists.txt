# Value types, geometry and the Draco codec. No network; the disk only through file_io and
# data_dirs.
add_library(hybridmap_core STATIC
  pose.cc
  point_cloud.cc
  draco_codec.cc
  isolated_call.cc
  hybrid_codec.cc
  hybrid_size.cc
  tile_key.cc
  data_dirs.cc
  file_io.cc
  ply_mesh.cc
  stats.cc
  scan_outliers.cc)
# Where the shared data is found (core/data_dirs.h): the source and build trees, the install's
# data dir and its place relative to the programs (GNUInstallDirs, included at the top level).
file(RELATIVE_PATH HYBRIDMAP_BIN_TO_DATA "${CMAKE_INSTALL_FULL_BINDIR}"
     "${HYBRIDMAP_INSTALL_FULL_DATADIR}")
set_source_files_properties(data_dirs.cc PROPERTIES COMPILE_DEFINITIONS
  "HYBRIDMAP_DATA_SOURCE_DIR=\"${PROJECT_SOURCE_DIR}\";HYBRIDMAP_DATA_BINARY_DIR=\"${PROJECT_BINARY_DIR}\";HYBRIDMAP_DATA_INSTALL_DIR=\"${HYBRIDMAP_INSTALL_FULL_DATADIR}\";HYBRIDMAP_DATA_BIN_TO_DATA=\"${HYBRIDMAP_BIN_TO_DATA}\"")
target_include_directories(hybridmap_core PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(hybridmap_core
  PUBLIC Eigen3::Eigen absl::status absl::statusor absl::strings
  PRIVATE draco::draco absl::str_format)
hybridmap_set_warnings(hybridmap_core)

if(HYBRIDMAP_BUILD_TESTS)
  hybridmap_add_test(NAME core_test
    SOURCES pose_test.cc draco_codec_test.cc hybrid_codec_test.cc hybrid_size_test.cc
      parallel_for_test.cc data_dirs_test.cc isolated_call_test.cc stats_test.cc
      file_io_test.cc ply_mesh_test.cc scan_outliers_test.cc
    LIBS hybridmap_core Threads::Threads)
endif()
