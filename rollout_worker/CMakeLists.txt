# marla_rollout: trajectory collection (the actor on a VecEnv, complete episodes out) and the
# rollout-worker process of the distributed runtime. No LibTorch: workers infer with Eigen.
add_library(marla_rollout STATIC collector.cc worker_client.cc)
target_link_libraries(marla_rollout PUBLIC marla_policies marla_wire PRIVATE spdlog::spdlog marla_warnings)

add_executable(marla-worker worker_main.cc)
target_link_libraries(marla-worker PRIVATE marla_rollout CLI11::CLI11 spdlog::spdlog marla_warnings)
