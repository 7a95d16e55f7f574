# web/: the gateway of `hybridmap web` (HTTP JSON API, server-sent events, the viewer page) over
# the client library. cpp-httplib from Debian (libcpp-httplib-dev).
pkg_check_modules(HTTPLIB REQUIRED IMPORTED_TARGET cpp-httplib)
add_library(hybridmap_web STATIC
  gateway.cc
  json.cc
  web_command.cc)
target_include_directories(hybridmap_web PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(hybridmap_web
  PUBLIC hybridmap_client CLI11::CLI11
  PRIVATE PkgConfig::HTTPLIB nlohmann_json::nlohmann_json absl::strings absl::str_format
          Threads::Threads)
hybridmap_set_warnings(hybridmap_web)
