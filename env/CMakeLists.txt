# marla_env: the scenario and its simulator. ExperimentConfig → EnvSpec (validated once),
# VecEnv (E episodes × K agents, structure of arrays), the episode draws and random streams, the
# scenario's identity, and the pooled code's common view (kept by VecEnv for
# env.pooled_code_view and by the pooled-code rule alike). It runs no policy: what an observation needs from outside (the
# peer-evidence increments) comes in the EnvSpec.
add_library(marla_env STATIC config.cc env_spec.cc episode_draws.cc pooled_code_view.cc scenario_identity.cc vec_env.cc vec_env_agent.cc vec_env_policy_io.cc)
target_link_libraries(marla_env PUBLIC marla_process marla_proto Eigen3::Eigen PRIVATE marla_warnings)
target_compile_options(marla_env PRIVATE -O3)
