// ReplaySource: recorded observations for marla-field --replay, so a deployed team can be run on
// real sensor data instead of the simulator's draws.
//
// The file is CSV with the header `episode,anomaly,agent,step,process,value`: in episode
// `episode`, whose anomalous process is `anomaly`, the `step`-th sample (0, 1, ...) of agent
// `agent`, if it samples `process`, has value `value`. A recording made by polling every process
// at every step has one row per process per step; an agent that asks for a sample the file does
// not have is put out of the episode (the field cannot make one up). Every row is checked: a
// value out of range or not finite, an agent or process outside the scenario, a process the agent
// cannot sample, an episode whose rows disagree on its anomaly, or a repeated row is refused
// with the line number and field.
#ifndef MARLA_FIELD_REPLAY_H_
#define MARLA_FIELD_REPLAY_H_

#include <cstdint>
#include <map>
#include <optional>
#include <stdexcept>
#include <string>
#include <tuple>
#include <vector>

#include "env/env_spec.h"

namespace marla {

class ReplayError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

class ReplaySource {
 public:
  // Reads and checks the whole file; throws ReplayError naming the path, line and field.
  static ReplaySource Load(const std::string& path, const EnvSpec& spec);

  const std::vector<int64_t>& episodes() const { return episodes_; }  // ascending
  int anomaly(int64_t episode) const { return anomaly_.at(episode); }
  std::optional<double> Value(int64_t episode, int agent, int step, int process) const;

 private:
  std::vector<int64_t> episodes_;
  std::map<int64_t, int> anomaly_;
  std::map<std::tuple<int64_t, int, int, int>, double> values_;
};

}  // namespace marla

#endif  // MARLA_FIELD_REPLAY_H_
