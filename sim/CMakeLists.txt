# The simulator and the furniture library generator. No PCL here: Eigen, Embree, nlohmann_json,
# libzip, tinyobjloader, CLI11, spdlog.
get_filename_component(HYBRIDMAP_SIM_REPO_ROOT "${CMAKE_CURRENT_SOURCE_DIR}/.." ABSOLUTE)
find_package(embree 3.13 REQUIRED)
# Debian's libzip CMake config needs the libzip-tools binaries; pkg-config does not.
pkg_check_modules(LIBZIP REQUIRED IMPORTED_TARGET libzip)
find_package(tinyobjloader REQUIRED)

# Scene, models, ray casting, sensors, motion: everything a run needs, in memory.
add_library(hybridmap_sim STATIC
  mesh.cc
  furniture_catalog.cc
  model_library.cc
  scene.cc
  raycaster.cc
  sensors.cc
  motion.cc
  simulation.cc)
target_include_directories(hybridmap_sim PUBLIC ${HYBRIDMAP_SIM_REPO_ROOT})
target_link_libraries(hybridmap_sim
  PUBLIC hybridmap_core Eigen3::Eigen absl::status absl::statusor absl::strings
  PRIVATE embree PkgConfig::LIBZIP tinyobjloader::tinyobjloader nlohmann_json::nlohmann_json
          spdlog::spdlog Threads::Threads)
hybridmap_set_warnings(hybridmap_sim)

# The library's VFH view signatures, computed by the hybrid pass's code (PCL lives there).
add_library(hybridmap_sim_signatures STATIC model_signatures.cc)
target_link_libraries(hybridmap_sim_signatures
  PUBLIC hybridmap_sim absl::statusor
  PRIVATE hybridmap_hybrid absl::strings)
hybridmap_set_warnings(hybridmap_sim_signatures)

# The `hybridmap simulate` / `hybridmap library` commands (CLI11) and the run writer.
# Live streaming (`--server`) goes through the client library.
add_library(hybridmap_sim_commands STATIC
  run_writer.cc
  fleet.cc
  live_stream.cc
  sim_commands.cc)
target_link_libraries(hybridmap_sim_commands
  PUBLIC hybridmap_sim hybridmap_io hybridmap_client CLI11::CLI11
  PRIVATE hybridmap_sim_signatures spdlog::spdlog nlohmann_json::nlohmann_json)
hybridmap_set_warnings(hybridmap_sim_commands)

# Development binary until the `hybridmap` CLI wires the commands in.
add_executable(hybridmap-sim hybridmap_sim_main.cc)
target_link_libraries(hybridmap-sim PRIVATE hybridmap_sim_commands)
hybridmap_set_warnings(hybridmap-sim)

if(HYBRIDMAP_BUILD_TESTS)
  hybridmap_add_test(NAME sim_test
    SOURCES mesh_test.cc model_library_test.cc sensors_test.cc simulation_test.cc run_writer_test.cc
            live_stream_test.cc fleet_test.cc
    LIBS hybridmap_sim hybridmap_sim_commands hybridmap_io nlohmann_json::nlohmann_json
    TIMEOUT 60)
  target_compile_definitions(sim_test PRIVATE
    HYBRIDMAP_MODELS_DIR="${HYBRIDMAP_SIM_REPO_ROOT}/models"
    HYBRIDMAP_SIM_DIR="${CMAKE_CURRENT_SOURCE_DIR}")
endif()

# Optional: the VRML files checked by an independent reader (Debian's libcoin-dev).
find_package(Coin CONFIG QUIET)
if(HYBRIDMAP_BUILD_TESTS AND Coin_FOUND)
  hybridmap_add_test(NAME sim_vrml_test
    SOURCES vrml_coin_test.cc
    LIBS hybridmap_sim Coin::Coin
    TIMEOUT 60)
  target_compile_definitions(sim_vrml_test PRIVATE
    HYBRIDMAP_MODELS_DIR="${HYBRIDMAP_SIM_REPO_ROOT}/models")
endif()
