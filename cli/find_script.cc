#include "cli/find_script.h"

#include <filesystem>

#include "cli/local_cluster.h"

namespace marla {

std::string FindScript(const std::string& name, const std::string& given) {
  namespace fs = std::filesystem;
  const fs::path path =
      given.empty() ? fs::path(ExecutableDirectory()).parent_path() / "share" / "marla" / name : fs::path(given);
  std::error_code ec;
  if (fs::is_regular_file(path, ec)) return path.string();
  throw ScriptNotFound(name + " not found: tried " + path.string() +
                       (given.empty() ? " (share/marla/ beside the marla executable's directory)" : ""));
}

}  // namespace marla
