# Benchmarks (Google Benchmark). Each reports its rate as items (rays, points) per second.
find_package(benchmark REQUIRED)

if(TARGET hybridmap_sim)
  add_executable(raycast_bench raycast_bench.cc)
  target_link_libraries(raycast_bench PRIVATE hybridmap_sim benchmark::benchmark)
  target_compile_definitions(raycast_bench PRIVATE
    HYBRIDMAP_LAB_SCENE="${CMAKE_CURRENT_SOURCE_DIR}/../sim/scenes/lab.json")
  hybridmap_set_warnings(raycast_bench)
endif()
