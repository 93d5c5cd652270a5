# Benchmarks (Google Benchmark). Speed is measured here, never in unit tests.
add_executable(env_bench env_bench.cc)
target_link_libraries(env_bench PRIVATE marla_policies benchmark::benchmark marla_warnings)
if(NOT MARLA_BUILD_LEARNER)
  return()  # the other benchmarks measure the learner
endif()
add_executable(ppo_bench ppo_bench.cc)
target_link_libraries(ppo_bench PRIVATE marla_learner marla_rollout marla_torch benchmark::benchmark marla_warnings)
# A bench executable (a system throughput over sockets and threads, not a microbenchmark).
add_executable(ingest_bench ingest_bench.cc)
target_link_libraries(ingest_bench PRIVATE marla_learner marla_rollout nlohmann_json::nlohmann_json marla_warnings)
# The deployed team: an agent's decision latency and a loopback team's rounds per second (links
# the learner only to make the default actor).
add_executable(field_bench field_bench.cc)
target_link_libraries(field_bench PRIVATE marla_field marla_learner marla_rollout benchmark::benchmark marla_warnings)
