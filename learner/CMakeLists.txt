# marla_learner: PPO in LibTorch and the learner process of the distributed runtime. LibTorch
# is a PRIVATE dependency and never appears in a public header, so only the .cc files here
# pay its ~20 s compile time.

add_library(marla_learner STATIC ppo_learner.cc ppo_batch.cc warm_start.cc torch_actor.cc fused_ops.cc fused_adam.cc ppo_loss.cc ppo_math.cc expected_terminal_cost.cc demonstrations.cc run_directory.cc validation.cc training_driver.cc
            learner_server.cc learner_socket.cc session_table.cc data_parallel.cc learner_rank.cc ingest_report.cc rejection_log.cc peer_ledger.cc)
target_link_libraries(marla_learner PUBLIC marla_batch_check marla_policies marla_wire PRIVATE ${TORCH_LIBRARIES} spdlog::spdlog
                      nlohmann_json::nlohmann_json marla_warnings)
target_include_directories(marla_learner SYSTEM PRIVATE ${TORCH_INCLUDE_DIRS})
# metrics.prom: the run's metric families (no sockets, no torch; the format is process/prometheus_text.h).
target_sources(marla_learner PRIVATE run_metrics.cc)
# Tests of the loss terms include ppo_loss.h and need torch too.
add_library(marla_torch INTERFACE)
target_link_libraries(marla_torch INTERFACE ${TORCH_LIBRARIES})
target_include_directories(marla_torch SYSTEM INTERFACE ${TORCH_INCLUDE_DIRS})

add_executable(marla-learner learner_main.cc)
target_link_libraries(marla-learner PRIVATE marla_learner CLI11::CLI11 spdlog::spdlog marla_warnings)
# The fused functions' own loops (target_clones, one version per instruction set): -O3 and
# -fno-math-errno so that GCC vectorises them, the sqrt of Adam's step included.
set_source_files_properties(fused_ops.cc fused_adam.cc PROPERTIES COMPILE_OPTIONS "-O3;-fno-math-errno")
