// The Prometheus text exposition format (version 0.0.4), as read by node_exporter's textfile
// collector and by Prometheus itself: one `# HELP` and one `# TYPE` line per metric family,
// then its samples, `name{label="value",...} value`. No sockets here: the learner
// (learner/run_metrics.h) and the field (field/field_metrics.h) write the text to a file and
// node_exporter serves it, so neither opens a port of its own.
//
// Rendering checks what would make a scraper drop the whole file: metric and label names
// outside the allowed alphabets, a family or a label set given twice, a counter not named
// *_total or with a negative value. Such a mistake is a bug in the caller and throws
// std::invalid_argument; values that come from the run (label values, help text) are escaped.
#ifndef MARLA_PROCESS_PROMETHEUS_TEXT_H_
#define MARLA_PROCESS_PROMETHEUS_TEXT_H_

#include <string>
#include <string_view>
#include <utility>
#include <vector>

namespace marla {

using PromLabels = std::vector<std::pair<std::string, std::string>>;  // name, value

struct PromSample {
  PromLabels labels;
  double value = 0;
};

struct PromFamily {
  enum Type { kCounter, kGauge };
  std::string name, help;
  Type type = kGauge;
  std::vector<PromSample> samples;  // a family without samples is left out of the text
};

// [a-zA-Z_:][a-zA-Z0-9_:]* and [a-zA-Z_][a-zA-Z0-9_]* (names starting "__" are reserved).
bool IsValidPromMetricName(std::string_view name);
bool IsValidPromLabelName(std::string_view name);
// A label value inside its double quotes: \ → \\, " → \", newline → \n.
std::string EscapePromLabelValue(std::string_view value);
// Help text: \ → \\, newline → \n (quotes stay as they are).
std::string EscapePromHelp(std::string_view help);
// Integers up to 2^53 exactly ("1234"), other finite values in the shortest form that reads
// back to the same double, and +Inf, -Inf, NaN as the format spells them.
std::string FormatPromValue(double value);

// A family of one unlabelled sample.
PromFamily PromCounter(std::string name, std::string help, double value);
PromFamily PromGauge(std::string name, std::string help, double value);

// The exposition text of `families`, in the given order; `common_labels` (e.g. run="...") go
// first on every sample. Throws std::invalid_argument naming the offending family.
std::string RenderPromText(const std::vector<PromFamily>& families, const PromLabels& common_labels = {});

}  // namespace marla

#endif  // MARLA_PROCESS_PROMETHEUS_TEXT_H_
