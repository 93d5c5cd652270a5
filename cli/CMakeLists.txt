# The `marla` command: thin main over marla_cli (one file per subcommand).
add_library(marla_cli STATIC eval_command.cc keygen_command.cc local_cluster.cc train_command.cc trainer.cc)
target_link_libraries(marla_cli PUBLIC marla_rollout marla_learner CLI11::CLI11 PRIVATE marla_warnings)

add_executable(marla marla_main.cc)
target_link_libraries(marla PRIVATE marla_cli marla_warnings)
