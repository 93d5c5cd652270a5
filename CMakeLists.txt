cmake_minimum_required(VERSION 3.25)
project(marla LANGUAGES CXX VERSION 0.1.0)
# Every executable (marla, marla-learner, marla-worker, benchmarks, tests) lands in build/bin,
# so `marla train --workers N` finds its siblings next to itself.
set(CMAKE_RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bin)

if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()
set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)

# MARLA_FUZZ_ONLY: the clang sub-build of the libFuzzer targets (configured by the main build
# below into build/fuzz): only the rooms up to batch_check/ and tests/fuzz/, instrumented.
option(MARLA_FUZZ_ONLY "Build only the libFuzzer targets (needs clang)" OFF)
if(MARLA_FUZZ_ONLY)
  find_package(Protobuf REQUIRED)
  find_package(ZLIB REQUIRED)
  find_package(Eigen3 3.4 REQUIRED NO_MODULE)
  find_package(PkgConfig REQUIRED)
  pkg_check_modules(ZMQ REQUIRED IMPORTED_TARGET libzmq)
  add_library(marla_warnings INTERFACE)
  add_compile_options(-fsanitize=fuzzer-no-link,address,undefined -fno-sanitize-recover=undefined -g)
  add_link_options(-fsanitize=address,undefined)
  add_subdirectory(proto)
  foreach(room process env evaluation policies wire batch_check)
    add_subdirectory(${room})
  endforeach()
  add_subdirectory(tests/fuzz)
  return()
endif()

# MARLA_SANITIZE: an instrumented build of everything, for the tests that start threads:
#   cmake -S . -B build-tsan -DMARLA_SANITIZE=thread -DCMAKE_BUILD_TYPE=RelWithDebInfo
#   cmake -S . -B build-asan -DMARLA_SANITIZE=address,undefined -DCMAKE_BUILD_TYPE=RelWithDebInfo
# (README "Sanitizers" says which tests to run). Debian's LibTorch and libzmq are not
# instrumented, so ThreadSanitizer sees only MARLA's own accesses.
set(MARLA_SANITIZE "" CACHE STRING "Sanitizers for every target: thread, or address,undefined (empty: none)")
if(MARLA_SANITIZE)
  if(NOT MARLA_SANITIZE MATCHES "^(thread|address|undefined|address,undefined|undefined,address)$")
    message(FATAL_ERROR "MARLA_SANITIZE=${MARLA_SANITIZE}: choose thread, or address,undefined")
  endif()
  add_compile_options(-fsanitize=${MARLA_SANITIZE} -fno-omit-frame-pointer -g)
  add_link_options(-fsanitize=${MARLA_SANITIZE})
endif()

find_package(Protobuf REQUIRED)
find_package(ZLIB REQUIRED)
find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(spdlog REQUIRED)
find_package(CLI11 REQUIRED)
find_package(nlohmann_json 3 REQUIRED)
find_package(GTest REQUIRED)
find_package(benchmark REQUIRED)
find_package(PkgConfig REQUIRED)
# libzmq ships only a pkg-config file on Debian; cppzmq (zmq.hpp) is header-only on top of it.
pkg_check_modules(ZMQ REQUIRED IMPORTED_TARGET libzmq)
# MARLA_BUILD_LEARNER=OFF: a rollout host without LibTorch builds marla-worker, the libraries
# it needs (every room but learner/ and cli/), their tests and env_bench; no LibTorch.
option(MARLA_BUILD_LEARNER "Build the LibTorch learner and the marla command (OFF: worker-only)" ON)
if(MARLA_BUILD_LEARNER)
  # LibTorch: its imported targets are directory-scoped, so found here for learner/ and tests/.
  find_package(Torch REQUIRED)
else()
  message(STATUS "marla: worker-only build (MARLA_BUILD_LEARNER=OFF): no learner/, cli/, LibTorch")
endif()

# MARLA_WERROR=ON (CI): every warning of marla_warnings fails the build.
option(MARLA_WERROR "Treat compiler warnings in MARLA's own code as errors" OFF)

# Warnings and the standard live on an interface target, not in global flags.
add_library(marla_warnings INTERFACE)
target_compile_options(marla_warnings INTERFACE -Wall -Wextra -Wpedantic -Wshadow -Wno-unused-parameter)
if(MARLA_WERROR)
  target_compile_options(marla_warnings INTERFACE -Werror)
  # GCC 12's -Wrestrict misfires on inlined std::string copies (GCC bug 105329): it stays a
  # warning there, so a false positive cannot fail the build.
  if(CMAKE_CXX_COMPILER_ID STREQUAL "GNU" AND CMAKE_CXX_COMPILER_VERSION VERSION_LESS 13)
    target_compile_options(marla_warnings INTERFACE -Wno-error=restrict)
  endif()
endif()
target_compile_features(marla_warnings INTERFACE cxx_std_20)

# Every library is position-independent code, so the Python module links the same static
# libraries as the binaries. -fno-semantic-interposition keeps GCC inlining calls inside a
# library as it does for an executable (no symbol of ours is interposed).
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
if(CMAKE_CXX_COMPILER_ID STREQUAL "GNU")
  add_compile_options(-fno-semantic-interposition)
endif()

# The rooms, each one static library, in the order they may include each other (ARCHITECTURE.md).
add_subdirectory(proto)
foreach(room process env evaluation policies wire batch_check comparison rollout_worker)
  add_subdirectory(${room})
endforeach()
add_subdirectory(field)
if(MARLA_BUILD_LEARNER)
  add_subdirectory(learner)
  add_subdirectory(cli)
endif()
add_subdirectory(bench)
# The Python module (skipped with a configure message where pybind11 is missing).
option(MARLA_BUILD_PYTHON "Build the marla Python module (python/)" ON)
if(MARLA_BUILD_PYTHON)
  add_subdirectory(python)
endif()

# The fuzz targets, when clang is there (deploy/setup.sh installs it): an instrumented
# sub-build in build/fuzz, rebuilt incrementally with the main build.
find_program(MARLA_CLANGXX NAMES clang++ clang++-14)
# The sanitized and the worker-only builds skip the fuzz sub-build.
if(MARLA_CLANGXX AND NOT MARLA_SANITIZE AND MARLA_BUILD_LEARNER)
  include(ExternalProject)
  ExternalProject_Add(marla_fuzz
    SOURCE_DIR ${PROJECT_SOURCE_DIR}
    BINARY_DIR ${CMAKE_BINARY_DIR}/fuzz
    CMAKE_ARGS -DMARLA_FUZZ_ONLY=ON -DCMAKE_CXX_COMPILER=${MARLA_CLANGXX} -DCMAKE_BUILD_TYPE=RelWithDebInfo
    INSTALL_COMMAND ""
    BUILD_ALWAYS ON)
endif()

enable_testing()
add_subdirectory(tests)
