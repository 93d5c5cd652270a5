# marla_batch_check: what the learner checks in a worker's batch before it trains on it: the
# value checks (trajectory_check.h) and the verifier that adds staleness and the behaviour
# log-probabilities (batch_verifier.h). No LibTorch, so the fuzz build links it.
add_library(marla_batch_check STATIC batch_verifier.cc trajectory_check.cc)
target_link_libraries(marla_batch_check PUBLIC marla_wire marla_policies PRIVATE marla_warnings)
target_compile_options(marla_batch_check PRIVATE -O3)
