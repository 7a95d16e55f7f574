# Test and benchmark support for mapping/: the only mapping folder that may depend on sim/.
# Synthetic scenes with known ground truth (plain Eigen ray casting) and simulated runs.
add_library(hybridmap_mapping_testing STATIC synthetic_room.cc sim_run.cc floor_plan.cc)
target_link_libraries(hybridmap_mapping_testing
  PUBLIC hybridmap_mapping hybridmap_core
  PRIVATE hybridmap_io absl::strings)
hybridmap_set_warnings(hybridmap_mapping_testing)

# Simulated lab maps with ground truth and object scoring, for the hybrid tests and benchmark.
add_library(hybridmap_hybrid_testing STATIC hybrid_lab.cc)
target_link_libraries(hybridmap_hybrid_testing
  PUBLIC hybridmap_hybrid hybridmap_sim hybridmap_core
  PRIVATE absl::strings absl::str_format)
hybridmap_set_warnings(hybridmap_hybrid_testing)
