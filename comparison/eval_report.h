// Rendering evaluation summaries: the human table printed by `marla eval` and its JSON form.
#ifndef MARLA_COMPARISON_EVAL_REPORT_H_
#define MARLA_COMPARISON_EVAL_REPORT_H_

#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "env/env_spec.h"
#include "evaluation/eval_stats.h"

namespace marla {

// Which columns the table shows. kCompact fits a 100-column terminal for K = 2 and short policy
// names: policy, Bayes risk ± CI, team error, mean samples per agent, bits per episode (and the
// paired difference). kWide adds every agent's error and ASS with CIs, the horizon rate and the
// bits per message.
enum class TableColumns { kCompact, kWide };

// One row per summary; `best` (or -1) is marked with '*'. With several rows, a last column gives
// each row's Bayes risk minus that of row `reference` (default -1: the best), paired episode by
// episode (PairedDifference). Restricted layouts get a column for the rate of episodes in
// which no agent named the anomaly.
std::string FormatEvalTable(const EnvSpec& spec, const std::vector<EvalSummary>& rows, int best = -1,
                            int reference = -1, TableColumns columns = TableColumns::kCompact);

// {"episodes", "bayes_risk", "bayes_risk_ci95", "agents": [{"error_rate", "error_rate_ci95",
//  "avg_samples", "avg_samples_ci95"}...], plus policy, team and message fields}.
nlohmann::json EvalSummaryToJson(const EvalSummary& summary);

// What `marla eval --json` writes (and marla.evaluate returns): one policy's
// EvalSummaryToJson, or for several {"episodes", "sweep": [...], "best", "best_policy"} plus,
// with `reference` >= 0, "paired_with" and each row's "minus_paired_with" (and _ci95); always
// "seed" and "scenario".
nlohmann::json EvalResultsToJson(const EnvSpec& spec, const std::vector<EvalSummary>& rows, int64_t episodes,
                                 uint64_t seed, int reference);

// Index of the summary with the lowest Bayes risk (-1 if empty).
int BestByBayesRisk(const std::vector<EvalSummary>& rows);

// Index of the lowest Bayes risk among rows [first, end) whose policy is `kind`:P, e.g. the best
// fusion of a sweep (-1 if there is none).
int BestOfKind(const std::vector<EvalSummary>& rows, const std::string& kind, size_t first = 0);

// Index of the lowest Bayes risk among the decentralized rows [first, end): the bar a learned
// team is measured against (-1 if there is none).
int BestDecentralized(const std::vector<EvalSummary>& rows, size_t first = 0);

}  // namespace marla

#endif  // MARLA_COMPARISON_EVAL_REPORT_H_
