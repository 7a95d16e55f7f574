# server/mapping: the PCL registration pipeline. Pure math: core, PCL, Eigen, absl — no gRPC, no
# protobuf, no SQLite. PCL is PRIVATE: no public header of this folder includes it.
find_package(PCL 1.13 REQUIRED COMPONENTS common filters registration kdtree search)

# PCL-free helpers (voxel downsampling, tiles, trajectory error): cheap for storage/service/tests.
add_library(hybridmap_mapping_geometry STATIC
  voxel.cc
  tiles.cc
  ate.cc
  correlative_search.cc
  point_index.cc
  planar_laser.cc)
target_include_directories(hybridmap_mapping_geometry PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(hybridmap_mapping_geometry
  PUBLIC hybridmap_core absl::status absl::statusor
  PRIVATE absl::flat_hash_map absl::strings nanoflann::nanoflann)
hybridmap_set_warnings(hybridmap_mapping_geometry)

# The pipeline. Each TU that includes PCL registration headers costs ~1 min: one per method.
add_library(hybridmap_mapping STATIC
  options.cc
  preprocess.cc
  local_map.cc
  scan_registrar.cc
  matcher_ndt.cc
  matcher_icp.cc
  matcher_gicp.cc)
target_include_directories(hybridmap_mapping PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(hybridmap_mapping
  PUBLIC hybridmap_mapping_geometry hybridmap_core absl::status absl::statusor
  PRIVATE ${PCL_LIBRARIES} absl::flat_hash_map absl::strings absl::str_format Threads::Threads)
target_include_directories(hybridmap_mapping SYSTEM PRIVATE ${PCL_INCLUDE_DIRS})
target_compile_definitions(hybridmap_mapping PRIVATE ${PCL_DEFINITIONS})
hybridmap_set_warnings(hybridmap_mapping)

# The naive PCL baseline the issue's benchmarks compare against (SOR on the full scan, VoxelGrid,
# NDT seeded by raw odometry). Its own library so the pipeline does not compile it.
add_library(hybridmap_mapping_baseline STATIC baseline.cc)
target_include_directories(hybridmap_mapping_baseline PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(hybridmap_mapping_baseline
  PUBLIC hybridmap_core absl::status absl::statusor
  PRIVATE ${PCL_LIBRARIES})
target_include_directories(hybridmap_mapping_baseline SYSTEM PRIVATE ${PCL_INCLUDE_DIRS})
target_compile_definitions(hybridmap_mapping_baseline PRIVATE ${PCL_DEFINITIONS})
hybridmap_set_warnings(hybridmap_mapping_baseline)

# The hybrid pass (planes, clusters, recognition, meshes) and the library's view signatures.
# PCL-free public header (hybrid_pass.h); segmentation/features/surface stay in its .cc files.
find_package(PCL 1.13 REQUIRED COMPONENTS common filters kdtree search sample_consensus
             segmentation features surface registration io)
add_library(hybridmap_hybrid STATIC
  hybrid_options.cc
  hybrid_pass.cc
  hybrid_structure.cc
  hybrid_recognition.cc
  hybrid_library.cc
  hybrid_mesh.cc)
target_include_directories(hybridmap_hybrid PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(hybridmap_hybrid
  PUBLIC hybridmap_core Eigen3::Eigen absl::status absl::statusor
  PRIVATE hybridmap_mapping_geometry ${PCL_LIBRARIES} absl::strings absl::str_format
          nlohmann_json::nlohmann_json)
target_include_directories(hybridmap_hybrid SYSTEM PRIVATE ${PCL_INCLUDE_DIRS})
target_compile_definitions(hybridmap_hybrid PRIVATE ${PCL_DEFINITIONS})
hybridmap_set_warnings(hybridmap_hybrid)

if(HYBRIDMAP_BUILD_TESTS)
  # Synthetic scenes with known ground truth (plain Eigen ray casting), for tests and the bench.
  add_library(hybridmap_mapping_testing STATIC testing/synthetic_room.cc testing/sim_run.cc)
  target_link_libraries(hybridmap_mapping_testing
    PUBLIC hybridmap_mapping hybridmap_core
    PRIVATE hybridmap_io absl::strings)
  hybridmap_set_warnings(hybridmap_mapping_testing)

  hybridmap_add_test(NAME mapping_test
    SOURCES
      voxel_test.cc
      tiles_test.cc
      ate_test.cc
      correlative_search_test.cc
      point_index_test.cc
      planar_laser_test.cc
      local_map_test.cc
      preprocess_test.cc
      scan_registrar_test.cc
      sim_accuracy_test.cc
      real_scans_test.cc
    LIBS hybridmap_mapping hybridmap_mapping_testing hybridmap_io
    TIMEOUT 600)
  target_compile_definitions(mapping_test PRIVATE
    HYBRIDMAP_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
    HYBRIDMAP_BINARY_DIR="${PROJECT_BINARY_DIR}")

  # Pipeline benchmark (not part of ctest): ours vs the naive PCL baseline, medians printed.
  add_executable(mapping_pipeline_bench pipeline_bench.cc)
  target_link_libraries(mapping_pipeline_bench PRIVATE
    hybridmap_mapping hybridmap_mapping_baseline hybridmap_mapping_testing hybridmap_io)
  hybridmap_set_warnings(mapping_pipeline_bench)
endif()

# The naive PCL sequence the hybrid benchmark compares against (not used by the service).
add_library(hybridmap_hybrid_baseline STATIC hybrid_baseline.cc)
target_link_libraries(hybridmap_hybrid_baseline
  PUBLIC hybridmap_hybrid hybridmap_core
  PRIVATE ${PCL_LIBRARIES})
target_include_directories(hybridmap_hybrid_baseline SYSTEM PRIVATE ${PCL_INCLUDE_DIRS})
target_compile_definitions(hybridmap_hybrid_baseline PRIVATE ${PCL_DEFINITIONS})
hybridmap_set_warnings(hybridmap_hybrid_baseline)

if(HYBRIDMAP_BUILD_TESTS)
  # Simulated lab maps with ground truth and scoring, for the hybrid tests and benchmark.
  add_library(hybridmap_hybrid_testing STATIC hybrid_testing.cc)
  target_link_libraries(hybridmap_hybrid_testing
    PUBLIC hybridmap_hybrid hybridmap_sim hybridmap_core
    PRIVATE absl::strings absl::str_format)
  hybridmap_set_warnings(hybridmap_hybrid_testing)
endif()

if(HYBRIDMAP_BUILD_TESTS)
  hybridmap_add_test(NAME hybrid_test
    SOURCES hybrid_pass_test.cc hybrid_real_test.cc
    LIBS hybridmap_hybrid hybridmap_hybrid_testing hybridmap_sim_signatures hybridmap_io
         hybridmap_mapping_geometry
    TIMEOUT 120)
  target_compile_definitions(hybrid_test PRIVATE HYBRIDMAP_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
endif()
