# The `marla` command: thin main over marla_cli (one file per subcommand).
add_library(marla_cli STATIC eval_command.cc experiment.cc experiment_command.cc keygen_command.cc local_cluster.cc render_command.cc train_command.cc trainer.cc)
target_link_libraries(marla_cli PUBLIC marla_rollout marla_learner CLI11::CLI11 PRIVATE nlohmann_json::nlohmann_json marla_warnings)
# Where `marla experiment` finds deploy/experiments/report.py.
target_compile_definitions(marla_cli PRIVATE MARLA_SOURCE_DIR="${PROJECT_SOURCE_DIR}")

add_executable(marla marla_main.cc)
target_link_libraries(marla PRIVATE marla_cli marla_warnings)
