// Helpers shared by the tests: specs from config text.
#ifndef MARLA_TESTS_TEST_UTIL_H_
#define MARLA_TESTS_TEST_UTIL_H_

#include <string>

#include "common/config.h"

namespace marla::testing {

inline EnvSpec SpecFromText(const std::string& env_body) {
  return MakeEnvSpec(ParseExperimentConfig("env { " + env_body + " }", "<test>").env(), "<test>");
}

}  // namespace marla::testing

#endif  // MARLA_TESTS_TEST_UTIL_H_
