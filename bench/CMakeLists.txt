# Benchmarks (Google Benchmark). Speed is measured here, never in unit tests.
add_executable(env_bench env_bench.cc)
target_link_libraries(env_bench PRIVATE marla_common benchmark::benchmark marla_warnings)
add_executable(ppo_bench ppo_bench.cc)
target_link_libraries(ppo_bench PRIVATE marla_learner marla_rollout benchmark::benchmark marla_warnings)
