# libFuzzer targets (clang only; built by the top level's MARLA_FUZZ_ONLY sub-build into
# build/fuzz/bin). ctest runs each for a fixed number of inputs (tests/CMakeLists.txt).
foreach(target fuzz_worker_envelope fuzz_learner_envelope fuzz_config)
  add_executable(${target} ${target}.cc)
  target_link_libraries(${target} PRIVATE marla_batch_check)
  target_link_options(${target} PRIVATE -fsanitize=fuzzer)
endforeach()
