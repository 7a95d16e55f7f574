# The map store's interface and record types (map_store.h), no backend: storage/sqlite/ is the
# SQLite implementation, and the engine and the handlers see only the interface.
add_library(hybridmap_storage STATIC map_store.cc)
target_include_directories(hybridmap_storage PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(hybridmap_storage
  PUBLIC hybridmap_core absl::status absl::statusor absl::strings)
hybridmap_set_warnings(hybridmap_storage)

add_subdirectory(sqlite)
