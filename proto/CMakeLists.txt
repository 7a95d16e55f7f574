# The API contract, hybridmap.v1: generated C++ messages and gRPC stubs in one library.
set(HYBRIDMAP_PROTOS
  ${CMAKE_CURRENT_SOURCE_DIR}/hybridmap/v1/types.proto
  ${CMAKE_CURRENT_SOURCE_DIR}/hybridmap/v1/ingest.proto
  ${CMAKE_CURRENT_SOURCE_DIR}/hybridmap/v1/admin.proto
  ${CMAKE_CURRENT_SOURCE_DIR}/hybridmap/v1/query.proto
  ${CMAKE_CURRENT_SOURCE_DIR}/hybridmap/v1/access.proto)
set(HYBRIDMAP_PROTOS ${HYBRIDMAP_PROTOS} PARENT_SCOPE)

set(GEN_DIR ${CMAKE_CURRENT_BINARY_DIR}/gen)
file(MAKE_DIRECTORY ${GEN_DIR})
set(GEN_SRCS)
foreach(proto ${HYBRIDMAP_PROTOS})
  get_filename_component(name ${proto} NAME_WE)
  set(base ${GEN_DIR}/hybridmap/v1/${name})
  list(APPEND GEN_SRCS ${base}.pb.cc ${base}.grpc.pb.cc)
  add_custom_command(
    OUTPUT ${base}.pb.cc ${base}.pb.h ${base}.grpc.pb.cc ${base}.grpc.pb.h
    COMMAND protobuf::protoc
      --proto_path=${CMAKE_CURRENT_SOURCE_DIR}
      --cpp_out=${GEN_DIR} --grpc_out=${GEN_DIR}
      --plugin=protoc-gen-grpc=${GRPC_CPP_PLUGIN}
      ${proto}
    DEPENDS ${proto} protobuf::protoc gRPC::grpc_cpp_plugin
    COMMENT "protoc ${name}.proto"
    VERBATIM)
endforeach()

add_library(hybridmap_proto STATIC ${GEN_SRCS})
target_include_directories(hybridmap_proto SYSTEM PUBLIC ${GEN_DIR})
target_link_libraries(hybridmap_proto PUBLIC protobuf::libprotobuf gRPC::grpc++)

# Wire ↔ domain conversions shared by server and client (the one place they meet).
add_library(hybridmap_wire STATIC wire.cc)
target_include_directories(hybridmap_wire PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(hybridmap_wire
  PUBLIC hybridmap_proto hybridmap_core absl::statusor absl::strings
  PRIVATE ZLIB::ZLIB)
hybridmap_set_warnings(hybridmap_wire)

if(HYBRIDMAP_BUILD_TESTS)
  hybridmap_add_test(NAME wire_test SOURCES wire_test.cc LIBS hybridmap_wire)
endif()
