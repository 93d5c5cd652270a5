#include "field/field_metrics.h"

#include <spdlog/spdlog.h>

#include <filesystem>

#include "process/checkpoint_file.h"

namespace marla {
namespace {

double D(int64_t v) { return static_cast<double>(v); }

}  // namespace

std::vector<PromFamily> FieldMetricFamilies(const FieldMetricsSnapshot& s) {
  const FieldReport& r = *s.report;
  std::vector<PromFamily> f;
  f.push_back(PromCounter("marla_field_episodes_total",
                          "Episodes scored (those a resumed --results file held included)", D(s.episodes)));
  f.push_back(PromGauge("marla_field_episodes_planned", "Episodes this field plays in all", D(s.planned)));
  f.push_back(PromGauge("marla_field_episodes_resumed", "Episodes the --results file held when the field started",
                        D(r.resumed)));
  f.push_back(PromCounter("marla_field_rounds_total", "Rounds paced by this field process", D(r.rounds)));
  f.push_back(PromGauge("marla_field_agents", "Seats in the team (K)", D(s.agents)));
  f.push_back(PromGauge("marla_field_agents_seated", "Seats held by a joined agent process now", D(s.seated)));
  PromFamily out{"marla_field_agent_out_episodes_total",
                 "Episodes an agent was put out of (missed --act-deadline-ms or broke the protocol), by agent",
                 PromFamily::kCounter,
                 {}};
  for (size_t k = 0; k < s.agent_out.size(); ++k)
    out.samples.push_back({{{"agent", std::to_string(k)}}, D(s.agent_out[k])});
  f.push_back(std::move(out));
  f.push_back(PromCounter("marla_field_agent_timeouts_total",
                          "Agents put out of an episode for missing the act deadline", D(r.agent_timeouts)));
  f.push_back(PromCounter("marla_field_refused_frames_total",
                          "Frames refused: unparsable, from an unknown sender, or breaking the protocol",
                          D(r.refused)));
  f.push_back(
      PromCounter("marla_field_stale_acts_total", "Well-formed acts for another round (late), ignored", D(r.stale)));
  f.push_back(
      PromCounter("marla_field_joins_total", "AgentHello messages accepted (first joins and rejoins)", D(r.joins)));
  f.push_back(PromCounter("marla_field_replay_missing_total", "Samples asked for that the --replay file does not have",
                          D(r.replay_missing)));
  if (s.episodes > 0) {  // no episode, no mean: left out rather than NaN
    f.push_back(
        PromGauge("marla_field_bayes_risk", "Mean Bayes risk of the episodes scored so far", s.bayes_risk.mean));
    f.push_back(
        PromGauge("marla_field_bayes_risk_ci95", "Half-width of the 95% interval of that mean", s.bayes_risk.ci95));
  }
  f.push_back(PromGauge("marla_field_finished", "1 once the field has ended (every episode played, or stopped)",
                        s.finished ? 1.0 : 0.0));
  return f;
}

FieldMetricsFile::FieldMetricsFile(std::string path)
    : path_(std::move(path)), labels_{{"field", std::filesystem::path(path_).stem().string()}} {}

bool FieldMetricsFile::Due() const {
  return !last_write_ || std::chrono::steady_clock::now() - *last_write_ >= kInterval;
}

void FieldMetricsFile::Write(const FieldMetricsSnapshot& snapshot) {
  last_write_ = std::chrono::steady_clock::now();
  std::vector<PromFamily> families = FieldMetricFamilies(snapshot);
  families.push_back(PromCounter("marla_field_metrics_write_failures_total",
                                 "Writes of this file that failed (seen once a write succeeds again)",
                                 static_cast<double>(write_failures_)));
  try {
    WriteFileAtomically(path_, RenderPromText(families, labels_));
    if (failing_) spdlog::info("{} written again after {} failed writes", path_, write_failures_);
    failing_ = false;
  } catch (const CheckpointError& e) {
    ++write_failures_;
    if (!failing_) spdlog::error("{} (the metrics file is not updated until a write succeeds)", e.what());
    failing_ = true;
  }
}

}  // namespace marla
