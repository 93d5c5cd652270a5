# marla_wire: what learner and workers exchange. TrajectoryBatch and its message, the frame
# limits, the ZeroMQ socket settings both ends share, and CURVE keys.
add_library(marla_wire STATIC curve.cc wire.cc)
target_link_libraries(marla_wire PUBLIC marla_env marla_proto PkgConfig::ZMQ PRIVATE marla_warnings)
target_compile_options(marla_wire PRIVATE -O3)
