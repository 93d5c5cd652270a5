# One test binary per module, mirroring the tree; every test has a TIMEOUT and a label.
include(GoogleTest)

function(marla_test name)
  cmake_parse_arguments(T "" "TIMEOUT;LABEL" "SOURCES;LIBS" ${ARGN})
  add_executable(${name} ${T_SOURCES})
  target_link_libraries(${name} PRIVATE ${T_LIBS} GTest::gtest_main marla_warnings)
  target_include_directories(${name} PRIVATE ${PROJECT_SOURCE_DIR})
  target_compile_definitions(${name} PRIVATE MARLA_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
  gtest_discover_tests(${name} DISCOVERY_TIMEOUT 30 PROPERTIES TIMEOUT ${T_TIMEOUT} LABELS ${T_LABEL})
endfunction()

marla_test(process_test
  SOURCES process/checkpoint_file_test.cc process/quoted_test.cc
  LIBS marla_process marla_env TIMEOUT 60 LABEL unit)
marla_test(env_test
  SOURCES env/config_test.cc env/learned_symbols_test.cc env/pooled_code_view_test.cc env/quantized_evidence_test.cc env/scenario_identity_test.cc env/vec_env_test.cc
  LIBS marla_comparison TIMEOUT 120 LABEL unit)
marla_test(evaluation_test
  SOURCES evaluation/evaluate_test.cc
  LIBS marla_comparison TIMEOUT 120 LABEL unit)
marla_test(policies_test
  SOURCES policies/policy_test.cc policies/actor_test.cc policies/actor_average_test.cc policies/aif_policy_test.cc
          policies/dense_kernels_test.cc
  LIBS marla_comparison TIMEOUT 120 LABEL unit)
marla_test(batch_check_test
  SOURCES batch_check/trajectory_check_test.cc
  LIBS marla_batch_check marla_rollout TIMEOUT 120 LABEL unit)
marla_test(comparison_test
  SOURCES comparison/make_policy_test.cc
  LIBS marla_comparison TIMEOUT 120 LABEL unit)
marla_test(rollout_worker_test
  SOURCES rollout_worker/collector_test.cc
  LIBS marla_rollout TIMEOUT 120 LABEL unit)

marla_test(field_test
  SOURCES field/field_metrics_test.cc field/peer_frame_test.cc field/replay_test.cc field/results_file_test.cc
          field/peer_endpoint_test.cc
  LIBS marla_field TIMEOUT 60 LABEL unit)
# The deployed team: marla-agent processes and the field on loopback, against the simulator.
marla_test(deployed_test
  SOURCES field/deployed_test.cc
  LIBS marla_field TIMEOUT 300 LABEL integration)
target_compile_definitions(deployed_test PRIVATE MARLA_BIN_DIR="${CMAKE_RUNTIME_OUTPUT_DIRECTORY}")
add_dependencies(deployed_test marla-agent)
# The deployed team against a hostile neighbour: bad endpoints, scenarios, results files, frames.
marla_test(red_team_test
  SOURCES field/red_team_test.cc
  LIBS marla_field TIMEOUT 300 LABEL integration)
target_compile_definitions(red_team_test PRIVATE MARLA_BIN_DIR="${CMAKE_RUNTIME_OUTPUT_DIRECTORY}")
add_dependencies(red_team_test marla-agent marla-field)

# The seed corpora's generator (run by hand: build/bin/make_fuzz_seeds tests/fuzz/corpus).
add_executable(make_fuzz_seeds fuzz/make_seeds.cc)
target_link_libraries(make_fuzz_seeds PRIVATE marla_rollout marla_batch_check marla_warnings)

# The room map of ARCHITECTURE.md against every include of the tree.
add_test(NAME architecture_rooms COMMAND /usr/bin/python3 ${PROJECT_SOURCE_DIR}/tests/deploy/check_rooms.py
                                         ${PROJECT_SOURCE_DIR})
set_tests_properties(architecture_rooms PROPERTIES TIMEOUT 60 LABELS unit)

# The container and Kubernetes recipes, as far as they can be checked without a cluster.
add_test(NAME deploy_manifests COMMAND /usr/bin/python3 ${PROJECT_SOURCE_DIR}/tests/deploy/check_manifests.py
                                       ${PROJECT_SOURCE_DIR})
set_tests_properties(deploy_manifests PROPERTIES TIMEOUT 60 LABELS unit)

# The worker-only build (MARLA_BUILD_LEARNER=OFF) stops here: the rest needs the learner.
if(NOT MARLA_BUILD_LEARNER)
  return()
endif()

marla_test(learner_test
  SOURCES learner/ppo_test.cc learner/lr_drop_test.cc learner/ppo_batch_test.cc learner/factored_loss_test.cc learner/recurrent_actor_test.cc learner/process_symbols_test.cc
          learner/fused_ops_test.cc learner/fused_adam_test.cc learner/expected_terminal_cost_test.cc learner/peer_ledger_test.cc
          learner/prometheus_text_test.cc
          learner/session_table_test.cc learner/training_driver_test.cc learner/data_parallel_test.cc
  LIBS marla_learner marla_rollout marla_torch TIMEOUT 120 LABEL unit)
marla_test(cli_test
  SOURCES cli/average_command_test.cc cli/eval_command_test.cc cli/trainer_test.cc
  LIBS marla_cli nlohmann_json::nlohmann_json TIMEOUT 120 LABEL unit)
# Training from scratch and comparing with the classical rules (minutes each).
marla_test(learning_test
  SOURCES cli/learning_test.cc
  LIBS marla_cli TIMEOUT 900 LABEL learning)
target_compile_definitions(learning_test PRIVATE MARLA_LEARNING_TEST_STEPS=1500000
                           MARLA_DEFAULT_SCENARIO_TEST_STEPS=1500000)
# `marla experiment`: suite validation, and the smoke suite end to end (real processes).
marla_test(experiment_test
  SOURCES cli/experiment_test.cc
  LIBS marla_cli nlohmann_json::nlohmann_json TIMEOUT 400 LABEL integration)
target_compile_definitions(experiment_test PRIVATE MARLA_BIN_DIR="${CMAKE_RUNTIME_OUTPUT_DIRECTORY}")
add_dependencies(experiment_test marla marla-learner marla-worker)
# Real marla-learner / marla-worker processes on loopback (the executables are dependencies).
marla_test(runtime_test
  SOURCES integration/runtime_test.cc integration/fault_proxy.cc
  LIBS marla_wire nlohmann_json::nlohmann_json TIMEOUT 300 LABEL integration)
target_compile_definitions(runtime_test PRIVATE MARLA_BIN_DIR="${CMAKE_RUNTIME_OUTPUT_DIRECTORY}")
add_dependencies(runtime_test marla marla-learner marla-worker)
# A hostile worker that joins properly and sends well-formed batches whose values lie.
marla_test(hostile_worker_test
  SOURCES integration/hostile_worker_test.cc integration/hostile_worker.cc
  LIBS marla_learner marla_rollout nlohmann_json::nlohmann_json TIMEOUT 400 LABEL integration)
target_compile_definitions(hostile_worker_test PRIVATE MARLA_BIN_DIR="${CMAKE_RUNTIME_OUTPUT_DIRECTORY}")
add_dependencies(hostile_worker_test marla-learner marla-worker)
add_executable(checkpoint_writer integration/checkpoint_writer.cc)
target_link_libraries(checkpoint_writer PRIVATE marla_learner marla_warnings)
add_dependencies(runtime_test checkpoint_writer)
# One learner, 16 workers and a schedule of faults (MARLA_SOAK_SECONDS, 45 by default).
marla_test(soak_test
  SOURCES integration/soak_test.cc
  LIBS marla_process marla_env nlohmann_json::nlohmann_json TIMEOUT 420 LABEL soak)
target_compile_definitions(soak_test PRIVATE MARLA_BIN_DIR="${CMAKE_RUNTIME_OUTPUT_DIRECTORY}")
add_dependencies(soak_test marla marla-learner marla-worker)

# Each fuzz target for a fixed number of inputs (10-20 s each here); new inputs go to
# build/fuzz/corpus-*, never into the source tree. Longer runs: README "Fuzzing".
if(TARGET marla_fuzz)
  foreach(name worker_envelope learner_envelope config)
    set(seeds ${PROJECT_SOURCE_DIR}/tests/fuzz/corpus/${name})
    if(name STREQUAL "config")
      set(seeds ${PROJECT_SOURCE_DIR}/deploy/configs)
    endif()
    set(runs 1000000)
    if(name STREQUAL "config")
      set(runs 300000)
    endif()
    set(work ${CMAKE_BINARY_DIR}/fuzz/corpus-${name})
    file(MAKE_DIRECTORY ${work})
    add_test(NAME fuzz_${name}
             COMMAND ${CMAKE_BINARY_DIR}/fuzz/bin/fuzz_${name} -runs=${runs} -max_len=65536 -rss_limit_mb=2048
                     ${work} ${seeds})
    set_tests_properties(fuzz_${name} PROPERTIES TIMEOUT 180 LABELS fuzz)
  endforeach()
endif()

# The Slurm recipes (a training job; a suite as a job array) on a single-node Slurm cluster the test brings up (skipped, exit 77, where
# Slurm is not installed or cannot start).
add_test(NAME slurm_recipe COMMAND ${PROJECT_SOURCE_DIR}/tests/slurm/slurm_test.sh ${PROJECT_SOURCE_DIR}
                                   ${CMAKE_RUNTIME_OUTPUT_DIRECTORY})
set_tests_properties(slurm_recipe PROPERTIES TIMEOUT 540 LABELS slurm SKIP_RETURN_CODE 77)

# docs/results: every kept suite's report regenerates byte for byte from its kept files.
add_test(NAME reports_regenerate COMMAND /usr/bin/python3 ${PROJECT_SOURCE_DIR}/tests/reports/report_test.py
                                            ${PROJECT_SOURCE_DIR})
set_tests_properties(reports_regenerate PROPERTIES TIMEOUT 120 LABELS deploy SKIP_RETURN_CODE 77)

# Training several seeds and selecting on held-out episodes (deploy/experiments/best_of_seeds.py).
add_test(NAME deploy_best_of_seeds COMMAND /usr/bin/python3 ${PROJECT_SOURCE_DIR}/tests/deploy/best_of_seeds_test.py
                                           ${PROJECT_SOURCE_DIR} ${CMAKE_RUNTIME_OUTPUT_DIRECTORY})
set_tests_properties(deploy_best_of_seeds PROPERTIES TIMEOUT 300 LABELS integration)

# Pairing policies played on the same episodes in other configs (deploy/experiments/pair_episodes.py).
add_test(NAME deploy_pair_episodes COMMAND /usr/bin/python3 ${PROJECT_SOURCE_DIR}/tests/deploy/pair_episodes_test.py
                                           ${PROJECT_SOURCE_DIR})
set_tests_properties(deploy_pair_episodes PROPERTIES TIMEOUT 60 LABELS deploy)

# Pairing each trained cell of a suite with its best decentralized rule on fresh episodes
# (deploy/experiments/pair_with_best.py).
add_test(NAME deploy_pair_with_best COMMAND /usr/bin/python3 ${PROJECT_SOURCE_DIR}/tests/deploy/pair_with_best_test.py
                                            ${PROJECT_SOURCE_DIR} ${CMAKE_RUNTIME_OUTPUT_DIRECTORY})
set_tests_properties(deploy_pair_with_best PROPERTIES TIMEOUT 300 LABELS integration)

# The Python module's tests (pytest: tests/python), where python/ built the module; skipped
# (exit 77) where it did not.
if(TARGET marla_python AND MARLA_PYTEST_PYTHON)
  add_test(NAME python_module COMMAND ${MARLA_PYTEST_PYTHON} -m pytest -q -p no:cacheprovider
                                      ${PROJECT_SOURCE_DIR}/tests/python)
  set_tests_properties(python_module PROPERTIES TIMEOUT 300 LABELS python
    ENVIRONMENT "PYTHONPATH=${CMAKE_BINARY_DIR}/python;MARLA_BIN_DIR=${CMAKE_RUNTIME_OUTPUT_DIRECTORY};MARLA_SOURCE_DIR=${PROJECT_SOURCE_DIR}")
  # What each symbol of a learned code says (deploy/experiments/symbol_code.py, on the module).
  add_test(NAME deploy_symbol_code COMMAND ${MARLA_PYTEST_PYTHON} ${PROJECT_SOURCE_DIR}/tests/deploy/symbol_code_test.py
                                           ${PROJECT_SOURCE_DIR} ${CMAKE_RUNTIME_OUTPUT_DIRECTORY})
  set_tests_properties(deploy_symbol_code PROPERTIES TIMEOUT 300 LABELS python
    ENVIRONMENT "PYTHONPATH=${CMAKE_BINARY_DIR}/python")
else()
  add_test(NAME python_module COMMAND sh -c "echo 'marla Python module not built (see the configure output): skipped'; exit 77")
  set_tests_properties(python_module PROPERTIES TIMEOUT 10 LABELS python SKIP_RETURN_CODE 77)
endif()

# metrics.prom through Debian's prometheus-node-exporter (textfile collector) into a real
# prometheus, queried over its HTTP API, for marla-learner and the in-process trainer; skipped
# (exit 77) where the daemons are not installed or cannot start.
add_test(NAME prometheus_metrics COMMAND /usr/bin/python3 ${PROJECT_SOURCE_DIR}/tests/prometheus/prometheus_test.py
                                         ${PROJECT_SOURCE_DIR} ${CMAKE_RUNTIME_OUTPUT_DIRECTORY})
set_tests_properties(prometheus_metrics PROPERTIES TIMEOUT 300 LABELS integration SKIP_RETURN_CODE 77)
