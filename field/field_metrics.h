// The field's metrics file (marla-field --metrics FILE.prom): its counters and gauges in the
// Prometheus text format (process/prometheus_text.h), for node_exporter's textfile collector to
// serve, as the learner's metrics.prom (docs/metrics.md). The file is replaced atomically
// (process/checkpoint_file.h) at most every kInterval while episodes are played, and once more
// when the field ends, with marla_field_finished 1.
//
// Every sample carries field="<the file's name without .prom>", so several fields read by one
// collector stay apart. A failed write is logged and counted, never fatal: metrics are not
// worth stopping a deployed team for.
#ifndef MARLA_FIELD_FIELD_METRICS_H_
#define MARLA_FIELD_FIELD_METRICS_H_

#include <chrono>
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "field/field_server.h"
#include "process/prometheus_text.h"

namespace marla {

struct FieldMetricsSnapshot {
  const FieldReport* report = nullptr;  // counters so far; its bayes_risk is not read
  MeanCi bayes_risk;                    // over the episodes scored so far (resumed ones included)
  int64_t episodes = 0;                 // scored so far, resumed ones included
  int64_t planned = 0;                  // episodes the run plays in all
  int agents = 0;                       // seats in the team (K)
  int seated = 0;                       // seats held by a joined agent now
  std::vector<int64_t> agent_out;       // per agent: episodes it was put out of
  bool finished = false;
};

std::vector<PromFamily> FieldMetricFamilies(const FieldMetricsSnapshot& snapshot);

class FieldMetricsFile {
 public:
  static constexpr std::chrono::seconds kInterval{2};
  explicit FieldMetricsFile(std::string path);
  bool Due() const;
  void Write(const FieldMetricsSnapshot& snapshot);

 private:
  std::string path_;
  PromLabels labels_;
  std::optional<std::chrono::steady_clock::time_point> last_write_;
  uint64_t write_failures_ = 0;
  bool failing_ = false;
};

}  // namespace marla

#endif  // MARLA_FIELD_FIELD_METRICS_H_
