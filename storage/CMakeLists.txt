# The map store's interface and record types (map_store.h) and the rules every backend shares
# (store_checks.h), no backend: storage/sqlite/ and storage/postgres/ are the implementations,
# and the engine and the handlers see only the interface.
add_library(hybridmap_storage STATIC map_store.cc store_checks.cc)
target_include_directories(hybridmap_storage PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(hybridmap_storage
  PUBLIC hybridmap_core absl::status absl::statusor absl::strings)
hybridmap_set_warnings(hybridmap_storage)

add_subdirectory(sqlite)
add_subdirectory(postgres)
if(HYBRIDMAP_BUILD_TESTS)
  add_subdirectory(contract)
endif()
