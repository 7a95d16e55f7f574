# Exports of the hybrid map (VRML, glTF, PLY, PCD, XML manifest). Core + Draco + JSON only.
add_library(hybridmap_export STATIC
  hybrid_export.cc
  vrml_writer.cc
  gltf_writer.cc
  xml_writer.cc)
target_include_directories(hybridmap_export PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(hybridmap_export
  PUBLIC hybridmap_core absl::status absl::statusor absl::strings
  PRIVATE draco::draco nlohmann_json::nlohmann_json)
hybridmap_set_warnings(hybridmap_export)

if(HYBRIDMAP_BUILD_TESTS)
  # Independent readers: Khronos glTF-Validator (npm, tools/), Open3D (python3-open3d) for PLY and
  # PCD, Python's xml.etree for the manifest, Coin3D for the VRML scene (below).
  find_program(HYBRIDMAP_NODE node)
  set(_validator "${PROJECT_SOURCE_DIR}/tools/node_modules/gltf-validator/package.json")
  hybridmap_add_test(NAME export_test
    SOURCES hybrid_export_test.cc
    LIBS hybridmap_export nlohmann_json::nlohmann_json
    TIMEOUT 120)
  target_compile_definitions(export_test PRIVATE
    HYBRIDMAP_MODELS_DIR="${PROJECT_SOURCE_DIR}/models"
    HYBRIDMAP_EXPORT_CHECKER="${CMAKE_CURRENT_SOURCE_DIR}/testing/check_exports.py"
    HYBRIDMAP_GLTF_VALIDATOR="${PROJECT_SOURCE_DIR}/tools/validate_gltf.js"
    HYBRIDMAP_NODE="${HYBRIDMAP_NODE}")
  find_package(Coin CONFIG QUIET)
  if(Coin_FOUND)
    hybridmap_add_test(NAME export_vrml_coin_test
      SOURCES vrml_coin_test.cc
      LIBS hybridmap_export Coin::Coin
      TIMEOUT 60)
    target_compile_definitions(export_vrml_coin_test PRIVATE
      HYBRIDMAP_MODELS_DIR="${PROJECT_SOURCE_DIR}/models")
  endif()
endif()
