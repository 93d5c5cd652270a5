#include "learner/run_metrics.h"

#include <spdlog/spdlog.h>

#include <cmath>
#include <filesystem>

#include "process/checkpoint_file.h"

namespace marla {
namespace {

// A gauge that has no value yet (NaN here) is left out rather than exported as NaN, so a
// dashboard shows "no data" instead of a line that is not a measurement.
PromFamily GaugeIfKnown(std::string name, std::string help, double value) {
  PromFamily family{std::move(name), std::move(help), PromFamily::kGauge, {}};
  if (!std::isnan(value)) family.samples.push_back({{}, value});
  return family;
}

double D(uint64_t v) { return static_cast<double>(v); }

}  // namespace

std::string RunLabel(const std::string& run_dir) {
  std::filesystem::path path(run_dir);
  if (path.filename().empty()) path = path.parent_path();  // a trailing slash
  const std::string name = path.filename().string();
  return name.empty() ? run_dir : name;
}

std::vector<PromFamily> RunMetricFamilies(const RunMetricsSnapshot& s) {
  const TrainProgress& p = s.progress;
  const bool updated = s.last_update.has_value();
  const double nan = std::nan("");
  std::vector<PromFamily> f;
  f.push_back({"marla_run_info",
               "Always 1; the driver label says which process writes the file",
               PromFamily::kGauge,
               {{{{"driver", s.driver}}, 1}}});
  f.push_back(PromGauge("marla_run_finished", "1 once the run is over (step budget reached or stopped), else 0",
                        s.finished ? 1 : 0));
  f.push_back(PromCounter("marla_agent_steps_total", "Agent-steps trained on (one agent's action in one episode step)",
                          D(p.agent_steps)));
  f.push_back(PromGauge("marla_agent_steps_budget", "Agent-steps the run trains for (ppo.total_agent_steps or --steps)",
                        D(p.total_steps)));
  f.push_back(PromCounter("marla_episodes_total", "Episodes trained on", D(p.episodes)));
  f.push_back(PromCounter("marla_updates_total", "PPO updates made", D(p.updates)));
  f.push_back(
      PromGauge("marla_policy_version", "Version of the current policy (one more per update)", D(p.policy_version)));
  f.push_back(PromGauge("marla_run_wall_seconds",
                        "Wall-clock seconds the run has trained, runs before a resume included", p.wall_seconds));
  f.push_back(GaugeIfKnown("marla_bayes_risk_moving_average",
                           "Bayes risk of the training batches, moving average (0.8 old + 0.2 new per update)",
                           updated ? p.bayes_risk_avg : nan));
  f.push_back(GaugeIfKnown("marla_error_rate_moving_average",
                           "Fraction of wrong agent decisions in the training batches, moving average",
                           updated ? p.error_rate_avg : nan));
  f.push_back(GaugeIfKnown("marla_validation_bayes_risk", "Bayes risk of the last validation on held-out episodes",
                           p.validation_risk));
  f.push_back(GaugeIfKnown("marla_best_validation_bayes_risk", "Lowest validation Bayes risk so far (best.ckpt)",
                           p.best_validation_risk));
  // The newest metrics.csv row, under the column's name.
  const MetricsRow row = s.last_update.value_or(MetricsRow{});
  auto last = [&](const char* name, const char* help, double value) {
    f.push_back(GaugeIfKnown(name, help, updated ? value : nan));
  };
  last("marla_batch_bayes_risk", "Bayes risk of the last update's batch", row.bayes_risk);
  last("marla_batch_error_rate", "Fraction of wrong agent decisions in the last update's batch", row.error_rate);
  last("marla_batch_avg_samples", "Samples an agent took before deciding, mean over the last batch", row.avg_samples);
  last("marla_policy_lag_mean", "Policy versions between the acting and the trained policy, mean over the last batch",
       row.policy_lag_mean);
  last("marla_policy_lag_max", "Policy versions between the acting and the trained policy, maximum in the last batch",
       D(row.policy_lag_max));
  last("marla_ppo_policy_loss", "PPO clipped policy loss of the last update", row.stats.policy_loss);
  last("marla_ppo_value_loss", "Value loss of the last update", row.stats.value_loss);
  last("marla_ppo_kl", "KL divergence between the policy before and after the last update", row.stats.kl);
  last("marla_ppo_kl_coeff", "KL penalty coefficient after the last update", row.stats.kl_coeff);
  last("marla_ppo_entropy", "Policy entropy in the last update", row.stats.entropy);
  last("marla_ppo_learning_rate", "Learning rate of the last update", row.stats.lr);
  last("marla_ppo_explained_variance", "Explained variance of the value function in the last update",
       row.stats.explained_variance);
  last("marla_ppo_clip_fraction", "Fraction of samples whose ratio was clipped in the last update",
       row.stats.clip_fraction);
  f.push_back(PromCounter("marla_dropped_updates_total", "Updates undone because their loss or result was not finite",
                          D(s.dropped_updates)));
  f.push_back(PromCounter("marla_metrics_write_failures_total",
                          "Rows of metrics.csv or validation.csv lost to failed writes", D(s.metrics_write_failures)));
  if (!s.ingest) return f;

  const IngestCounters& c = *s.ingest;
  f.push_back(PromGauge("marla_workers_connected", "Worker sessions open now", p.workers));
  f.push_back(PromCounter("marla_worker_sessions_joined_total", "Worker sessions started (a Hello answered)",
                          D(c.sessions_joined)));
  f.push_back(PromCounter("marla_worker_repeated_hellos_total",
                          "Hellos repeated by a joining worker, answered with the session it already has",
                          D(c.repeated_hellos)));
  f.push_back(PromCounter("marla_worker_sessions_timed_out_total",
                          "Worker sessions dropped after runtime.worker_timeout_ms of silence",
                          D(c.sessions_timed_out)));
  f.push_back(PromCounter("marla_received_bytes_total", "Bytes of worker messages received, before any check",
                          D(s.received_bytes)));
  f.push_back(
      PromCounter("marla_accepted_batches_total", "Trajectory batches that passed every check", D(c.accepted_batches)));
  f.push_back(PromCounter("marla_accepted_steps_total", "Agent-steps in accepted batches", D(c.accepted_steps)));
  f.push_back(PromCounter("marla_trained_steps_total", "Agent-steps this learner process put into updates",
                          D(c.trained_steps)));
  f.push_back(PromCounter("marla_decoded_steps_total", "Agent-steps decoded and dropped (marla-learner --ingest-only)",
                          D(c.decoded_steps)));
  f.push_back(PromGauge("marla_pending_steps", "Accepted agent-steps waiting for the next update", D(s.pending_steps)));
  PromFamily rejected{"marla_rejected_messages_total",
                      "Worker messages refused, by reason (ingest.json \"rejected\")",
                      PromFamily::kCounter,
                      {}};
  for (const auto& [reason, count] : c.rejected) rejected.samples.push_back({{{"reason", reason}}, D(count)});
  f.push_back(std::move(rejected));
  f.push_back(PromCounter("marla_stale_batches_total", "Batches dropped as older than the mode's policy lag allows",
                          D(c.stale_batches)));
  f.push_back(PromCounter("marla_stale_steps_total", "Agent-steps in stale batches", D(c.stale_steps)));
  f.push_back(
      PromCounter("marla_send_failures_total", "Messages to workers that ZeroMQ could not queue", D(c.send_failures)));
  f.push_back(PromCounter("marla_checkpoint_failures_total", "Periodic checkpoints that could not be written",
                          D(c.checkpoint_failures)));
  f.push_back(PromCounter("marla_dropped_update_steps_total", "Agent-steps in batches of undone updates",
                          D(c.dropped_update_steps)));
  f.push_back({"marla_curve_handshakes_total",
               "CURVE handshakes judged by the allow-list, by result",
               PromFamily::kCounter,
               {{{{"result", "admitted"}}, D(c.zap_admitted)}, {{{"result", "refused"}}, D(c.zap_refused)}}});
  f.push_back(
      PromGauge("marla_peers_tracked", "Connections the learner keeps per-peer accounts of", D(s.peers_tracked)));
  return f;
}

RunMetricsFile::RunMetricsFile(const std::string& run_dir)
    : path_((std::filesystem::path(run_dir) / "metrics.prom").string()), labels_{{"run", RunLabel(run_dir)}} {}

bool RunMetricsFile::Due(Clock::time_point now) const { return !last_write_ || now - *last_write_ >= kInterval; }

void RunMetricsFile::Write(const RunMetricsSnapshot& snapshot) {
  last_write_ = Clock::now();
  std::vector<PromFamily> families = RunMetricFamilies(snapshot);
  families.push_back(PromCounter("marla_metrics_prom_write_failures_total",
                                 "Writes of this file that failed (seen once a write succeeds again)",
                                 D(write_failures_)));
  try {
    WriteFileAtomically(path_, RenderPromText(families, labels_));
    if (failing_) spdlog::info("{} written again after {} failed writes", path_, write_failures_);
    failing_ = false;
  } catch (const CheckpointError& e) {  // e.g. a full disk: metrics are not worth stopping a run for
    ++write_failures_;
    if (!failing_) spdlog::error("{} (metrics.prom not updated until a write succeeds)", e.what());
    failing_ = true;
  }
}

}  // namespace marla
