// FindScript: where `marla` finds the Python scripts it runs (report.py, render.py). The path
// given on the command line if any, else <the executable's directory>/../share/marla/<name>:
// build/share/marla/ for build/bin/marla (cli/CMakeLists.txt copies the scripts there at build
// time) and <prefix>/share/marla/ for an installed <prefix>/bin/marla (its install rule), so a
// binary never depends on where its sources were.
#ifndef MARLA_CLI_FIND_SCRIPT_H_
#define MARLA_CLI_FIND_SCRIPT_H_

#include <stdexcept>
#include <string>

namespace marla {

// what(): "<name> not found: tried <path>", with where that default path comes from.
class ScriptNotFound : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// `given` non-empty: that file, which must exist. Returns an existing path or throws.
std::string FindScript(const std::string& name, const std::string& given = "");

}  // namespace marla

#endif  // MARLA_CLI_FIND_SCRIPT_H_
