# The naive PCL sequences the benchmarks compare against; linked only by bench/ (never by the
# service). Registration: SOR on the full scan, VoxelGrid, NDT seeded by raw odometry. Hybrid: the
# textbook plane / cluster / mesh sequence.
add_library(hybridmap_mapping_baseline STATIC registration_baseline.cc)
target_include_directories(hybridmap_mapping_baseline PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(hybridmap_mapping_baseline PUBLIC hybridmap_core absl::status absl::statusor)
hybridmap_use_pcl(hybridmap_mapping_baseline)
hybridmap_set_warnings(hybridmap_mapping_baseline)

add_library(hybridmap_hybrid_baseline STATIC hybrid_baseline.cc)
target_link_libraries(hybridmap_hybrid_baseline PUBLIC hybridmap_hybrid hybridmap_core)
hybridmap_use_pcl(hybridmap_hybrid_baseline)
hybridmap_set_warnings(hybridmap_hybrid_baseline)
