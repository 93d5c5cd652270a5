# marla_rollout: drives environments with a policy (evaluation, trajectory collection) and the
# rollout-worker process of the distributed runtime. No LibTorch: workers infer with Eigen.
add_library(marla_rollout STATIC collector.cc make_policy.cc eval_report.cc worker_client.cc)
target_link_libraries(marla_rollout PUBLIC marla_common nlohmann_json::nlohmann_json PRIVATE spdlog::spdlog marla_warnings)

add_executable(marla-worker worker_main.cc)
target_link_libraries(marla-worker PRIVATE marla_rollout CLI11::CLI11 spdlog::spdlog marla_warnings)
