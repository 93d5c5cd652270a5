// Helpers shared by the tests: specs from config text, the run directory's CSV files.
#ifndef MARLA_TESTS_TEST_UTIL_H_
#define MARLA_TESTS_TEST_UTIL_H_

#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include "common/config.h"

namespace marla::testing {

inline EnvSpec SpecFromText(const std::string& env_body) {
  return MakeEnvSpec(ParseExperimentConfig("env { " + env_body + " }", "<test>").env(), "<test>");
}

// The lines of a CSV file split at commas (the run directory's CSVs quote nothing), the header
// line included unless `skip_header`. A missing file has no rows.
inline std::vector<std::vector<std::string>> ReadCsvRows(const std::filesystem::path& path, bool skip_header = true) {
  std::ifstream in(path);
  std::vector<std::vector<std::string>> rows;
  std::string line;
  if (skip_header) std::getline(in, line);
  while (std::getline(in, line)) {
    std::vector<std::string>& cells = rows.emplace_back();
    std::stringstream ss(line);
    for (std::string cell; std::getline(ss, cell, ',');) cells.push_back(cell);
  }
  return rows;
}

}  // namespace marla::testing

#endif  // MARLA_TESTS_TEST_UTIL_H_
