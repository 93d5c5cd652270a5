# marla_common: the environment, configs, classical policies and evaluation statistics.
# Also the wire format and socket settings both ends share (wire.h). No LibTorch here:
# everything above builds on it and it builds in seconds.
add_library(marla_common STATIC
  actor.cc
  actor_policy.cc
  aif_policy.cc
  checkpoint_file.cc
  classical_policies.cc
  config.cc
  curve.cc
  env_spec.cc
  eval_stats.cc
  observation_model.cc
  progress.cc
  prometheus_text.cc
  quoted.cc
  scenario_identity.cc
  stop_signal.cc
  subprocess.cc
  episode_draws.cc
  vec_env.cc
  vec_env_agent.cc
  wire.cc)
target_include_directories(marla_common PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(marla_common PUBLIC marla_proto Eigen3::Eigen PkgConfig::ZMQ PRIVATE ZLIB::ZLIB marla_warnings)
target_compile_options(marla_common PRIVATE -O3)
