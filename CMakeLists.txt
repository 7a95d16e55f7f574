cmake_minimum_required(VERSION 3.25)
# C is enabled because PCL's CMake config pulls VTK, whose MPI lookup needs it.
project(hybridmap VERSION 0.1.0 LANGUAGES C CXX)

if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()
set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)

find_program(CCACHE_PROGRAM ccache)
if(CCACHE_PROGRAM)
  set(CMAKE_CXX_COMPILER_LAUNCHER "${CCACHE_PROGRAM}")
  set(CMAKE_C_COMPILER_LAUNCHER "${CCACHE_PROGRAM}")
endif()

option(HYBRIDMAP_BUILD_TESTS "Build the test suite" ON)
option(HYBRIDMAP_BUILD_BENCH "Build the benchmarks" ON)
# The libFuzzer targets of fuzz/ (clang only, ASan + UBSan) and only the libraries they call, in a
# build directory of their own (scripts/fuzz makes it); nothing else is built then.
option(HYBRIDMAP_FUZZ "Build only the fuzz targets (clang, -fsanitize=fuzzer,address,undefined)" OFF)
if(HYBRIDMAP_FUZZ)
  if(NOT CMAKE_CXX_COMPILER_ID STREQUAL "Clang")
    message(FATAL_ERROR "HYBRIDMAP_FUZZ=ON needs clang (libFuzzer): configure with "
                        "-DCMAKE_CXX_COMPILER=clang++ -DCMAKE_C_COMPILER=clang (scripts/fuzz does)")
  endif()
  set(HYBRIDMAP_BUILD_TESTS OFF)
  set(HYBRIDMAP_BUILD_BENCH OFF)
endif()

# Real scans recorded by others (see ../shared/data/real/README.md): tests that need them run when
# they are found here or given with -DHYBRIDMAP_REAL_DATA_DIR / $HYBRIDMAP_REAL_DATA, and say that
# they were skipped otherwise.
if(NOT HYBRIDMAP_REAL_DATA_DIR)
  if(DEFINED ENV{HYBRIDMAP_REAL_DATA} AND NOT "$ENV{HYBRIDMAP_REAL_DATA}" STREQUAL "1")
    set(HYBRIDMAP_REAL_DATA_DIR "$ENV{HYBRIDMAP_REAL_DATA}")
  elseif(EXISTS "${CMAKE_CURRENT_SOURCE_DIR}/../shared/data/real/pcl_room_scans")
    get_filename_component(HYBRIDMAP_REAL_DATA_DIR "${CMAKE_CURRENT_SOURCE_DIR}/../shared/data/real"
                           ABSOLUTE)
  endif()
endif()
include(GNUInstallDirs)
# The model library and the scenes, installed (cmake --install) under DATADIR/hybridmap.
set(HYBRIDMAP_INSTALL_DATADIR "${CMAKE_INSTALL_DATADIR}/hybridmap")
set(HYBRIDMAP_INSTALL_FULL_DATADIR "${CMAKE_INSTALL_FULL_DATADIR}/hybridmap")
include(cmake/CompilerOptions.cmake)
include(cmake/Dependencies.cmake)
include(cmake/EmbedMigrations.cmake)

enable_testing()

add_subdirectory(proto)
add_subdirectory(core)
add_subdirectory(io)
add_subdirectory(export)
if(HYBRIDMAP_FUZZ)
  add_subdirectory(fuzz)
  return()
endif()
add_subdirectory(storage)
add_subdirectory(mapping)
add_subdirectory(engine)
add_subdirectory(service)
add_subdirectory(server)
add_subdirectory(client)
add_subdirectory(web)
add_subdirectory(cli)
add_subdirectory(sim)
if(HYBRIDMAP_BUILD_TESTS)
  add_subdirectory(tests)
  add_subdirectory(fuzz)  # the suite's short fuzz run (fuzz_short)
endif()

# `cmake --install build [--prefix P]`: the two programs, the model library and the scenes, where
# core/data_dirs.h looks for them.
install(TARGETS hybridmapd hybridmap RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
install(DIRECTORY models/ DESTINATION ${HYBRIDMAP_INSTALL_DATADIR}/models)
install(DIRECTORY sim/scenes/ DESTINATION ${HYBRIDMAP_INSTALL_DATADIR}/sim/scenes)
# The web viewer (`hybridmap web`): its page and the npm files it loads (scripts/setup installs
# them into tools/node_modules; without them the viewer says so and the API still works).
install(DIRECTORY web/page/ DESTINATION ${HYBRIDMAP_INSTALL_DATADIR}/web/page)
set(HYBRIDMAP_NODE_MODULES "${PROJECT_SOURCE_DIR}/tools/node_modules")
if(EXISTS "${HYBRIDMAP_NODE_MODULES}/three/package.json")
  set(web_modules "${HYBRIDMAP_INSTALL_DATADIR}/web/node_modules")
  install(FILES "${HYBRIDMAP_NODE_MODULES}/three/package.json"
          "${HYBRIDMAP_NODE_MODULES}/three/LICENSE" DESTINATION ${web_modules}/three)
  # The page loads the minified module (0.69 MB against 1.31 MB: the first view's bytes).
  install(FILES "${HYBRIDMAP_NODE_MODULES}/three/build/three.module.min.js"
          DESTINATION ${web_modules}/three/build)
  foreach(addon controls/OrbitControls.js renderers/CSS2DRenderer.js loaders/PLYLoader.js)
    get_filename_component(addon_dir "${addon}" DIRECTORY)
    install(FILES "${HYBRIDMAP_NODE_MODULES}/three/examples/jsm/${addon}"
            DESTINATION ${web_modules}/three/examples/jsm/${addon_dir})
  endforeach()
  install(FILES "${HYBRIDMAP_NODE_MODULES}/draco3d/draco_decoder_nodejs.js"
          "${HYBRIDMAP_NODE_MODULES}/draco3d/draco_decoder.wasm"
          "${HYBRIDMAP_NODE_MODULES}/draco3d/package.json" DESTINATION ${web_modules}/draco3d)
endif()
# `make package`: a Debian package of the above and a systemd unit (packaging/hybridmapd.service),
# its Depends computed by dpkg-shlibdeps. The programs find the data relative to themselves
# (/usr/bin/../share/hybridmap), whatever prefix this tree was configured with.
install(FILES packaging/hybridmapd.service DESTINATION lib/systemd/system)
# (cpack and `cmake --install` install what is built; `make package` builds first, with -j2)
set(CMAKE_SKIP_INSTALL_ALL_DEPENDENCY ON)
set(CPACK_GENERATOR DEB)
set(CPACK_PACKAGE_NAME hybridmap)
set(CPACK_PACKAGE_CONTACT "hybridmap developers <hybridmap@localhost>")
set(CPACK_PACKAGE_DESCRIPTION_SUMMARY "mapping service for indoor robots (hybridmapd, hybridmap, models, scenes, web viewer)")
set(CPACK_PACKAGING_INSTALL_PREFIX /usr)
set(CPACK_DEBIAN_FILE_NAME DEB-DEFAULT)
set(CPACK_DEBIAN_PACKAGE_SECTION misc)
set(CPACK_DEBIAN_PACKAGE_SHLIBDEPS ON)
set(CPACK_STRIP_FILES ON)
include(CPack)

if(HYBRIDMAP_BUILD_BENCH AND EXISTS "${CMAKE_CURRENT_SOURCE_DIR}/bench/CMakeLists.txt")
  add_subdirectory(bench)
endif()
