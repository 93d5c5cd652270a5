#include "field/replay.h"

#include <charconv>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "process/quoted.h"

namespace marla {
namespace {

// Rows a replay may hold: far beyond a recording of thousands of episodes, well below memory.
constexpr int64_t kMaxReplayRows = 50'000'000;

template <typename T>
T ParseNumber(const std::string& cell, const std::string& where, const char* field) {
  T value{};
  const char* end = cell.data() + cell.size();
  auto [ptr, ec] = std::from_chars(cell.data(), end, value);
  if (ec != std::errc() || ptr != end)
    throw ReplayError(where + ": " + field + " = " + Quoted(cell, 32) + ": not a number");
  return value;
}

}  // namespace

ReplaySource ReplaySource::Load(const std::string& path, const EnvSpec& spec) {
  // A device such as /dev/zero has no end and no newline: only a regular file is a replay.
  std::error_code ec;
  if (!std::filesystem::is_regular_file(path, ec)) {
    throw ReplayError("the replay file " + path + " is not a regular file (or cannot be read)");
  }
  std::ifstream in(path);
  if (!in) throw ReplayError("cannot read the replay file " + path);
  std::string line;
  if (!std::getline(in, line) ||
      line.substr(0, line.find_last_not_of('\r') + 1) != "episode,anomaly,agent,step,process,value") {
    throw ReplayError(path + ":1: expected the header episode,anomaly,agent,step,process,value");
  }
  ReplaySource source;
  int64_t number = 1;
  while (std::getline(in, line)) {
    ++number;
    if (!line.empty() && line.back() == '\r') line.pop_back();
    if (line.empty()) continue;
    const std::string where = path + ":" + std::to_string(number);
    if (static_cast<int64_t>(source.values_.size()) >= kMaxReplayRows) {
      throw ReplayError(where + ": more than " + std::to_string(kMaxReplayRows) + " rows");
    }
    std::vector<std::string> cells;
    std::stringstream ss(line);
    for (std::string cell; std::getline(ss, cell, ',');) cells.push_back(cell);
    if (cells.size() != 6) throw ReplayError(where + ": expected 6 fields, got " + std::to_string(cells.size()));
    const auto episode = ParseNumber<int64_t>(cells[0], where, "episode");
    const auto anomaly = ParseNumber<int>(cells[1], where, "anomaly");
    const auto agent = ParseNumber<int>(cells[2], where, "agent");
    const auto step = ParseNumber<int>(cells[3], where, "step");
    const auto process = ParseNumber<int>(cells[4], where, "process");
    double value = 0.0;
    try {
      size_t used = 0;
      value = std::stod(cells[5], &used);
      if (used != cells[5].size()) throw std::invalid_argument("trailing");
    } catch (const std::exception&) {
      throw ReplayError(where + ": value = " + Quoted(cells[5], 32) + ": not a number");
    }
    const int m = spec.num_processes;
    if (episode < 0 || episode > (int64_t{1} << 31))
      throw ReplayError(where + ": episode = " + cells[0] + ": must be in 0..2^31");
    if (anomaly < 0 || anomaly >= m)
      throw ReplayError(where + ": anomaly = " + cells[1] + ": must be in 0.." + std::to_string(m - 1));
    if (agent < 0 || agent >= spec.num_agents) {
      throw ReplayError(where + ": agent = " + cells[2] + ": must be in 0.." + std::to_string(spec.num_agents - 1));
    }
    if (step < 0 || step >= spec.horizon) {
      throw ReplayError(where + ": step = " + cells[3] + ": must be in 0.." + std::to_string(spec.horizon - 1));
    }
    if (process < 0 || process >= m || !spec.can_sample(agent, process)) {
      throw ReplayError(where + ": process = " + cells[4] + ": agent " + cells[2] + " cannot sample it");
    }
    if (!std::isfinite(value) || std::fabs(value) > 1e6)
      throw ReplayError(where + ": value = " + cells[5] + ": must be finite, |value| <= 1e6");
    auto [it, fresh] = source.anomaly_.emplace(episode, anomaly);
    if (!fresh && it->second != anomaly) {
      throw ReplayError(where + ": anomaly = " + cells[1] + ": episode " + cells[0] + " said " +
                        std::to_string(it->second) + " before");
    }
    if (!source.values_.emplace(std::make_tuple(episode, agent, step, process), value).second) {
      throw ReplayError(where + ": a second row for episode " + cells[0] + ", agent " + cells[2] + ", step " +
                        cells[3] + ", process " + cells[4]);
    }
  }
  if (source.anomaly_.empty()) throw ReplayError(path + ": no rows");
  for (const auto& [episode, anomaly] : source.anomaly_) source.episodes_.push_back(episode);
  return source;
}

std::optional<double> ReplaySource::Value(int64_t episode, int agent, int step, int process) const {
  const auto it = values_.find(std::make_tuple(episode, agent, step, process));
  if (it == values_.end()) return std::nullopt;
  return it->second;
}

}  // namespace marla
