# The wire and config schema. Generated code is compiled once into marla_proto.
set(MARLA_PROTOS marla/config.proto marla/field.proto marla/policy.proto marla/suite.proto marla/wire.proto)
set(generated_srcs)
set(generated_hdrs)
foreach(proto ${MARLA_PROTOS})
  get_filename_component(stem ${proto} NAME_WE)
  get_filename_component(dir ${proto} DIRECTORY)
  set(out_cc ${CMAKE_CURRENT_BINARY_DIR}/${dir}/${stem}.pb.cc)
  set(out_h ${CMAKE_CURRENT_BINARY_DIR}/${dir}/${stem}.pb.h)
  add_custom_command(
    OUTPUT ${out_cc} ${out_h}
    COMMAND protobuf::protoc --cpp_out=${CMAKE_CURRENT_BINARY_DIR} -I ${CMAKE_CURRENT_SOURCE_DIR}
            ${CMAKE_CURRENT_SOURCE_DIR}/${proto}
    DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/${proto} protobuf::protoc
    COMMENT "protoc ${proto}")
  list(APPEND generated_srcs ${out_cc})
  list(APPEND generated_hdrs ${out_h})
endforeach()

add_library(marla_proto STATIC ${generated_srcs})
target_include_directories(marla_proto SYSTEM PUBLIC ${CMAKE_CURRENT_BINARY_DIR})
target_link_libraries(marla_proto PUBLIC protobuf::libprotobuf)
target_compile_features(marla_proto PUBLIC cxx_std_20)
