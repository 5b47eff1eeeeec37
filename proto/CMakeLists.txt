# meshattn_proto: C++ messages and gRPC stubs of proto/meshattn/v1, proto/inference (the Open
# Inference Protocol) and proto/google/rpc.
set(MESHATTN_PROTOS
  ${CMAKE_CURRENT_SOURCE_DIR}/meshattn/v1/meshattn.proto
  ${CMAKE_CURRENT_SOURCE_DIR}/inference/grpc_predict_v2.proto
  ${CMAKE_CURRENT_SOURCE_DIR}/google/rpc/status.proto
)
set(MESHATTN_PROTO_OUT ${CMAKE_CURRENT_BINARY_DIR}/gen)
file(MAKE_DIRECTORY ${MESHATTN_PROTO_OUT})
get_target_property(MESHATTN_GRPC_PLUGIN gRPC::grpc_cpp_plugin LOCATION)

# grpc.health.v1 and grpc.reflection.v1alpha client stubs (the server side of both is gRPC's own),
# from Debian's grpc-proto package.
set(MESHATTN_SYSTEM_PROTO_SRCS)
foreach(rel grpc/health/v1/health grpc/reflection/v1alpha/reflection)
  find_file(MESHATTN_SYSTEM_PROTO_${rel} ${rel}.proto PATHS /usr/share/grpc-proto REQUIRED NO_DEFAULT_PATH)
  set(outs ${MESHATTN_PROTO_OUT}/${rel}.pb.cc ${MESHATTN_PROTO_OUT}/${rel}.pb.h
           ${MESHATTN_PROTO_OUT}/${rel}.grpc.pb.cc ${MESHATTN_PROTO_OUT}/${rel}.grpc.pb.h)
  add_custom_command(
    OUTPUT ${outs}
    COMMAND protobuf::protoc --proto_path=/usr/share/grpc-proto --cpp_out=${MESHATTN_PROTO_OUT}
            --grpc_out=${MESHATTN_PROTO_OUT} --plugin=protoc-gen-grpc=${MESHATTN_GRPC_PLUGIN}
            ${MESHATTN_SYSTEM_PROTO_${rel}}
    DEPENDS ${MESHATTN_SYSTEM_PROTO_${rel}} protobuf::protoc
    COMMENT "protoc ${rel}.proto")
  list(APPEND MESHATTN_SYSTEM_PROTO_SRCS ${outs})
endforeach()

set(MESHATTN_PROTO_SRCS)
foreach(proto ${MESHATTN_PROTOS})
  file(RELATIVE_PATH rel ${CMAKE_CURRENT_SOURCE_DIR} ${proto})
  string(REGEX REPLACE "\\.proto$" "" base ${rel})
  set(outs ${MESHATTN_PROTO_OUT}/${base}.pb.cc ${MESHATTN_PROTO_OUT}/${base}.pb.h)
  set(grpc_args)
  if(base MATCHES "^(meshattn|inference)/")
    list(APPEND outs ${MESHATTN_PROTO_OUT}/${base}.grpc.pb.cc ${MESHATTN_PROTO_OUT}/${base}.grpc.pb.h)
    set(grpc_args --grpc_out=${MESHATTN_PROTO_OUT} --plugin=protoc-gen-grpc=${MESHATTN_GRPC_PLUGIN})
  endif()
  add_custom_command(
    OUTPUT ${outs}
    COMMAND protobuf::protoc --proto_path=${CMAKE_CURRENT_SOURCE_DIR} --cpp_out=${MESHATTN_PROTO_OUT} ${grpc_args}
      ${proto}
    DEPENDS ${proto} protobuf::protoc
    COMMENT "protoc ${rel}")
  list(APPEND MESHATTN_PROTO_SRCS ${outs})
endforeach()

add_library(meshattn_proto ${MESHATTN_PROTO_SRCS} ${MESHATTN_SYSTEM_PROTO_SRCS})
target_include_directories(meshattn_proto SYSTEM PUBLIC ${MESHATTN_PROTO_OUT})
target_link_libraries(meshattn_proto PUBLIC protobuf::libprotobuf gRPC::grpc++)
