// RunMetricsFile: <run_dir>/metrics.prom, the run's counters and gauges in the Prometheus text
// format (process/prometheus_text.h), for node_exporter's textfile collector to serve
// (docs/metrics.md). Both drivers keep it: marla-learner (and so `marla train --workers N`)
// and the in-process trainer. The file is replaced atomically (process/checkpoint_file.h: a
// temp file "metrics.prom.tmp.PID", which the collector ignores, renamed over the old one), at
// most every kInterval and once more at the end, so a scrape never sees half a file and
// writing it costs nothing next to an update.
//
// Every sample carries run="<the run directory's name>", so the runs whose files one
// collector reads stay apart. Counters restart from the checkpoint on a resume (agent-steps,
// episodes, updates) or from 0 (the learner's message counters, which are per process);
// Prometheus's rate() and increase() treat both as counter resets.
#ifndef MARLA_LEARNER_RUN_METRICS_H_
#define MARLA_LEARNER_RUN_METRICS_H_

#include <chrono>
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "learner/ingest_report.h"
#include "learner/run_directory.h"
#include "process/progress.h"
#include "process/prometheus_text.h"

namespace marla {

struct RunMetricsSnapshot {
  std::string driver;                     // "learner" (marla-learner) or "trainer" (in-process marla train)
  TrainProgress progress;                 // the figures of the progress line (moving averages, validation)
  std::optional<MetricsRow> last_update;  // the newest metrics.csv row; none before the first update
  uint64_t dropped_updates = 0;           // updates undone (UpdateError)
  uint64_t metrics_write_failures = 0;    // RunDirectory::metrics_write_failures()
  bool finished = false;                  // the run is over: budget reached or stopped
  // marla-learner only; null in the in-process trainer, whose families for these are left out.
  const IngestCounters* ingest = nullptr;
  uint64_t received_bytes = 0;  // worker message bytes received, before any check
  int64_t pending_steps = 0;    // accepted agent-steps waiting for the next update
  uint64_t peers_tracked = 0;
};

// The metric families of a snapshot (docs/metrics.md lists them). Families with no value yet
// (the moving averages before the first update, validation when it is off) have no samples
// and so are left out of the file.
std::vector<PromFamily> RunMetricFamilies(const RunMetricsSnapshot& snapshot);

// The run label's value: the last component of the run directory ("runs/m3-20250101-120000/"
// → "m3-20250101-120000").
std::string RunLabel(const std::string& run_dir);

class RunMetricsFile {
 public:
  using Clock = std::chrono::steady_clock;
  static constexpr std::chrono::seconds kInterval{2};

  explicit RunMetricsFile(const std::string& run_dir);
  // kInterval has passed since the last write (true before the first one).
  bool Due(Clock::time_point now = Clock::now()) const;
  // Renders and replaces the file. Never throws: a failed write (a full disk) is logged once
  // until a write succeeds again, counted, and the run goes on.
  void Write(const RunMetricsSnapshot& snapshot);
  const std::string& path() const { return path_; }
  uint64_t write_failures() const { return write_failures_; }

 private:
  std::string path_;
  PromLabels labels_;
  std::optional<Clock::time_point> last_write_;
  uint64_t write_failures_ = 0;
  bool failing_ = false;
};

}  // namespace marla

#endif  // MARLA_LEARNER_RUN_METRICS_H_
