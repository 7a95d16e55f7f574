# fuzz/: libFuzzer targets of what hybridmap reads from others (docs/reliability.md, "Fuzzing").
#
# In the normal build this folder only adds the suite's short run (fuzz_short): scripts/fuzz
# configures a build of its own with clang and HYBRIDMAP_FUZZ=ON, runs every target over its
# corpus for a few seconds, and is skipped (exit 77) without clang.
if(NOT HYBRIDMAP_FUZZ)
  add_test(NAME fuzz_short
    COMMAND bash ${PROJECT_SOURCE_DIR}/scripts/fuzz --build-dir ${CMAKE_BINARY_DIR}/fuzz-build
            --seconds 10)
  set_tests_properties(fuzz_short PROPERTIES TIMEOUT 1800 LABELS fuzz SKIP_RETURN_CODE 77)
  return()
endif()

# HYBRIDMAP_FUZZ=ON: the product code the targets call is compiled with coverage for libFuzzer,
# ASan and UBSan (every UBSan report is fatal, so the fuzzer stops at it). Generated protobuf
# code, Draco, PCL and the other Debian libraries stay uninstrumented: a memory error in them
# shows as a crash, not as an ASan report.
set(HYBRIDMAP_FUZZ_FLAGS -fsanitize=fuzzer-no-link,address,undefined
    -fno-sanitize-recover=undefined -fno-omit-frame-pointer)
function(hybridmap_fuzz_instrument target)
  target_compile_options(${target} PRIVATE ${HYBRIDMAP_FUZZ_FLAGS})
endfunction()
foreach(lib hybridmap_core hybridmap_io hybridmap_wire hybridmap_export)
  hybridmap_fuzz_instrument(${lib})
endforeach()

# The server's scan intake (service/scan_intake.cc and what it calls), without the rest of
# hybridmap_service (handlers, gRPC services) and of the engine.
add_library(hybridmap_fuzz_intake STATIC
  ../service/scan_intake.cc
  ../service/conversion.cc
  ../engine/names.cc)
target_link_libraries(hybridmap_fuzz_intake PUBLIC hybridmap_wire hybridmap_core)
hybridmap_fuzz_instrument(hybridmap_fuzz_intake)

# hybridmapd's YAML config reader.
add_library(hybridmap_fuzz_daemon_options STATIC ../service/daemon_options.cc)
target_link_libraries(hybridmap_fuzz_daemon_options
  PUBLIC hybridmap_core gRPC::grpc++ PRIVATE yaml-cpp absl::str_format)
hybridmap_fuzz_instrument(hybridmap_fuzz_daemon_options)

# The simulator's scene reader and PLY mesh reader (no ray caster, no Embree).
pkg_check_modules(LIBZIP REQUIRED IMPORTED_TARGET libzip)
find_package(tinyobjloader REQUIRED)
add_library(hybridmap_fuzz_sim STATIC
  ../sim/scene.cc
  ../sim/mesh.cc
  ../sim/model_library.cc
  ../sim/furniture_catalog.cc)
target_link_libraries(hybridmap_fuzz_sim
  PUBLIC hybridmap_core Eigen3::Eigen absl::status absl::statusor absl::strings
  PRIVATE PkgConfig::LIBZIP tinyobjloader::tinyobjloader nlohmann_json::nlohmann_json)
hybridmap_fuzz_instrument(hybridmap_fuzz_sim)

add_custom_target(fuzz_all)
# hybridmap_add_fuzzer(NAME name SOURCE file.cc LIBS libs... [DEFINES d...])
function(hybridmap_add_fuzzer)
  cmake_parse_arguments(F "" "NAME;SOURCE" "LIBS;DEFINES" ${ARGN})
  add_executable(${F_NAME} ${F_SOURCE} fuzz_support.cc)
  target_link_libraries(${F_NAME} PRIVATE ${F_LIBS})
  target_compile_definitions(${F_NAME} PRIVATE ${F_DEFINES})
  hybridmap_set_warnings(${F_NAME})
  target_compile_options(${F_NAME} PRIVATE ${HYBRIDMAP_FUZZ_FLAGS})
  target_link_options(${F_NAME} PRIVATE -fsanitize=fuzzer,address,undefined)
  add_dependencies(fuzz_all ${F_NAME})
endfunction()

hybridmap_add_fuzzer(NAME fuzz_draco_scan SOURCE draco_scan_fuzzer.cc LIBS hybridmap_fuzz_intake)
hybridmap_add_fuzzer(NAME fuzz_scan_upload SOURCE scan_upload_fuzzer.cc
  LIBS hybridmap_fuzz_intake)
hybridmap_add_fuzzer(NAME fuzz_hybrid_tile SOURCE hybrid_tile_fuzzer.cc LIBS hybridmap_core)
hybridmap_add_fuzzer(NAME fuzz_pcd_scan SOURCE scan_file_fuzzer.cc LIBS hybridmap_io
  DEFINES HYBRIDMAP_FUZZ_SCAN_EXTENSION=".pcd")
hybridmap_add_fuzzer(NAME fuzz_ply_scan SOURCE scan_file_fuzzer.cc LIBS hybridmap_io
  DEFINES HYBRIDMAP_FUZZ_SCAN_EXTENSION=".ply")
hybridmap_add_fuzzer(NAME fuzz_model_ply SOURCE model_ply_fuzzer.cc LIBS hybridmap_core)
hybridmap_add_fuzzer(NAME fuzz_sim_mesh_ply SOURCE sim_mesh_ply_fuzzer.cc LIBS hybridmap_fuzz_sim)
hybridmap_add_fuzzer(NAME fuzz_scene SOURCE scene_fuzzer.cc LIBS hybridmap_fuzz_sim)
hybridmap_add_fuzzer(NAME fuzz_daemon_config SOURCE daemon_config_fuzzer.cc
  LIBS hybridmap_fuzz_daemon_options)

# Writes the seed corpora (fuzz/corpus/<target>/) from the product's own encoders and writers:
# `fuzz_seeds <repo>/fuzz/corpus`. Run by hand when a format changes; the seeds are committed.
add_executable(fuzz_seeds seed_generator.cc)
target_link_libraries(fuzz_seeds PRIVATE hybridmap_wire hybridmap_io hybridmap_fuzz_sim)
target_link_options(fuzz_seeds PRIVATE -fsanitize=address,undefined)
hybridmap_set_warnings(fuzz_seeds)
