# mapping/: the math. Core, Eigen, PCL, absl — no gRPC, no protobuf, no SQLite (tools/layering.txt).
# PCL is PRIVATE everywhere: no public header below this folder includes it; the one shared PCL
# helper is internal/pcl_util.h, for the .cc files of the PCL-linking libraries only.
find_package(PCL 1.13 REQUIRED COMPONENTS common filters kdtree search sample_consensus
             segmentation features surface registration io)

# hybridmap_use_pcl(target): PCL as a private dependency of one mapping library.
function(hybridmap_use_pcl target)
  target_link_libraries(${target} PRIVATE ${PCL_LIBRARIES})
  target_include_directories(${target} SYSTEM PRIVATE ${PCL_INCLUDE_DIRS})
  target_compile_definitions(${target} PRIVATE ${PCL_DEFINITIONS})
endfunction()

add_subdirectory(geometry)
add_subdirectory(registration)
add_subdirectory(hybrid)
add_subdirectory(baselines)
if(HYBRIDMAP_BUILD_TESTS)
  add_subdirectory(testing)
endif()
