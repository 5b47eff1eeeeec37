# meshattn_proto: C++ messages and gRPC stubs of proto/meshattn/v1 and proto/google/rpc.
set(MESHATTN_PROTOS
  ${CMAKE_CURRENT_SOURCE_DIR}/meshattn/v1/meshattn.proto
  ${CMAKE_CURRENT_SOURCE_DIR}/google/rpc/status.proto
)
set(MESHATTN_PROTO_OUT ${CMAKE_CURRENT_BINARY_DIR}/gen)
file(MAKE_DIRECTORY ${MESHATTN_PROTO_OUT})
get_target_property(MESHATTN_GRPC_PLUGIN gRPC::grpc_cpp_plugin LOCATION)

# grpc.health.v1 (client side: the server's health service is gRPC's default one), from Debian's
# grpc-proto package.
find_file(MESHATTN_HEALTH_PROTO grpc/health/v1/health.proto PATHS /usr/share/grpc-proto REQUIRED NO_DEFAULT_PATH)
add_custom_command(
  OUTPUT ${MESHATTN_PROTO_OUT}/grpc/health/v1/health.pb.cc ${MESHATTN_PROTO_OUT}/grpc/health/v1/health.pb.h
         ${MESHATTN_PROTO_OUT}/grpc/health/v1/health.grpc.pb.cc ${MESHATTN_PROTO_OUT}/grpc/health/v1/health.grpc.pb.h
  COMMAND protobuf::protoc --proto_path=/usr/share/grpc-proto --cpp_out=${MESHATTN_PROTO_OUT}
          --grpc_out=${MESHATTN_PROTO_OUT} --plugin=protoc-gen-grpc=${MESHATTN_GRPC_PLUGIN} ${MESHATTN_HEALTH_PROTO}
  DEPENDS ${MESHATTN_HEALTH_PROTO} protobuf::protoc
  COMMENT "protoc grpc/health/v1/health.proto")

set(MESHATTN_PROTO_SRCS)
foreach(proto ${MESHATTN_PROTOS})
  file(RELATIVE_PATH rel ${CMAKE_CURRENT_SOURCE_DIR} ${proto})
  string(REGEX REPLACE "\\.proto$" "" base ${rel})
  set(outs ${MESHATTN_PROTO_OUT}/${base}.pb.cc ${MESHATTN_PROTO_OUT}/${base}.pb.h)
  set(grpc_args)
  if(base MATCHES "^meshattn/")
    list(APPEND outs ${MESHATTN_PROTO_OUT}/${base}.grpc.pb.cc ${MESHATTN_PROTO_OUT}/${base}.grpc.pb.h)
    set(grpc_args --grpc_out=${MESHATTN_PROTO_OUT} --plugin=protoc-gen-grpc=${MESHATTN_GRPC_PLUGIN})
  endif()
  add_custom_command(
    OUTPUT ${outs}
    COMMAND protobuf::protoc --proto_path=${CMAKE_CURRENT_SOURCE_DIR} --cpp_out=${MESHATTN_PROTO_OUT} ${grpc_args} ${proto}
    DEPENDS ${proto} protobuf::protoc
    COMMENT "protoc ${rel}")
  list(APPEND MESHATTN_PROTO_SRCS ${outs})
endforeach()

add_library(meshattn_proto ${MESHATTN_PROTO_SRCS}
  ${MESHATTN_PROTO_OUT}/grpc/health/v1/health.pb.cc ${MESHATTN_PROTO_OUT}/grpc/health/v1/health.grpc.pb.cc)
target_include_directories(meshattn_proto SYSTEM PUBLIC ${MESHATTN_PROTO_OUT})
target_link_libraries(meshattn_proto PUBLIC protobuf::libprotobuf gRPC::grpc++)
