# marla_field: the deployed team. marla-field serves an episode's samples and paces rounds;
# marla-agent is one agent as a process of its own, talking to its peers only through the
# scheme's messages. No LibTorch: agents act through the Eigen actor.
add_library(marla_field STATIC agent.cc field_metrics.cc field_server.cc field_wire.cc peer_frame.cc replay.cc results_file.cc
  peer_endpoint.cc)
target_link_libraries(marla_field PUBLIC marla_comparison marla_wire PRIVATE spdlog::spdlog marla_warnings)

add_executable(marla-field field_main.cc)
target_link_libraries(marla-field PRIVATE marla_field CLI11::CLI11 spdlog::spdlog marla_warnings)
add_executable(marla-agent agent_main.cc)
target_link_libraries(marla-agent PRIVATE marla_field CLI11::CLI11 spdlog::spdlog marla_warnings)
