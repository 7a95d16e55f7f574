# `hybridmap`: a thin shell over hybridmap_client. One file per command group.
add_library(hybridmap_cli STATIC
  admin_commands.cc
  cli_common.cc
  eval_command.cc
  hybrid_commands.cc
  localize_command.cc
  map_commands.cc
  query_commands.cc
  raster.cc
  render_command.cc
  run_directory.cc
  upload_command.cc)
find_package(PNG REQUIRED)  # `hybridmap render`
target_include_directories(hybridmap_cli PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(hybridmap_cli
  PUBLIC hybridmap_client CLI11::CLI11
  PRIVATE hybridmap_io hybridmap_export hybridmap_mapping_geometry spdlog::spdlog nlohmann_json::nlohmann_json absl::strings
          PNG::PNG yaml-cpp
          absl::str_format OpenSSL::Crypto)
hybridmap_set_warnings(hybridmap_cli)

add_executable(hybridmap hybridmap_main.cc)
# sim/ registers `simulate` and `library` (defined after client/ in the top level; CMake resolves it).
target_link_libraries(hybridmap PRIVATE hybridmap_cli hybridmap_sim_commands hybridmap_web spdlog::spdlog)
hybridmap_set_warnings(hybridmap)

if(HYBRIDMAP_BUILD_TESTS)
  hybridmap_add_test(NAME client_cli_test
    SOURCES run_directory_test.cc
    LIBS hybridmap_cli hybridmap_io)
endif()
