#include "comparison/eval_report.h"

#include <algorithm>
#include <cstdio>
#include <functional>
#include <sstream>

namespace marla {
namespace {

std::string Fmt(const char* format, double a, double b) {
  char buf[64];
  std::snprintf(buf, sizeof buf, format, a, b);
  return buf;
}

std::string Pad(const std::string& s, size_t width) {
  return s.size() >= width ? s + " " : s + std::string(width - s.size(), ' ');
}

double MeanSamplesPerAgent(const EvalSummary& r) {
  double sum = 0;
  for (const auto& a : r.agents) sum += a.avg_samples.mean;
  return r.agents.empty() ? 0.0 : sum / static_cast<double>(r.agents.size());
}

// Index of the lowest Bayes risk among rows [first, end) that `keep` accepts (-1 if none).
int BestWhere(const std::vector<EvalSummary>& rows, size_t first, const std::function<bool(const EvalSummary&)>& keep) {
  int best = -1;
  for (size_t i = first; i < rows.size(); ++i) {
    if (!keep(rows[i])) continue;
    if (best < 0 || rows[i].bayes_risk.mean < rows[best].bayes_risk.mean) best = static_cast<int>(i);
  }
  return best;
}

}  // namespace

int BestByBayesRisk(const std::vector<EvalSummary>& rows) {
  return BestWhere(rows, 0, [](const EvalSummary&) { return true; });
}

int BestOfKind(const std::vector<EvalSummary>& rows, const std::string& kind, size_t first) {
  const std::string prefix = kind + ":";
  return BestWhere(rows, first, [&](const EvalSummary& r) { return r.policy.rfind(prefix, 0) == 0; });
}

int BestDecentralized(const std::vector<EvalSummary>& rows, size_t first) {
  return BestWhere(rows, first, [](const EvalSummary& r) { return !r.centralized; });
}

std::string FormatEvalTable(const EnvSpec& spec, const std::vector<EvalSummary>& rows, int best, int reference,
                            TableColumns columns) {
  std::ostringstream out;
  if (rows.empty()) return "no policies evaluated\n";
  const bool restricted = spec.restricted(), wide = columns == TableColumns::kWide;
  size_t name_width = 18;  // long names (checkpoint paths) widen the column instead of shifting rows
  for (const auto& r : rows) name_width = std::max(name_width, r.policy.size() + 2);
  out << "scenario: " << spec.Describe() << "\n";
  out << Pad("policy", name_width) << Pad("Bayes risk", 20);
  if (wide) {
    for (int k = 0; k < spec.num_agents; ++k) {
      out << Pad("agent " + std::to_string(k) + " error", 20) << Pad("agent " + std::to_string(k) + " ASS", 17);
    }
    out << Pad("team error", 20) << Pad("horizon", 9);
  } else {
    out << Pad("team error", 11) << Pad("samples/agent", 14);
  }
  if (restricted) out << Pad("none named", 11);
  if (reference < 0 || reference >= static_cast<int>(rows.size())) reference = best;
  const bool by_best = reference == best;
  const bool paired = reference >= 0 && rows.size() > 1;
  if (wide) out << Pad("bits/msg", 9);
  out << Pad("bits/episode", 14);
  if (paired) out << (by_best ? std::string("minus best (paired)") : "minus " + rows[reference].policy + " (paired)");
  out << "\n";
  for (size_t i = 0; i < rows.size(); ++i) {
    const EvalSummary& r = rows[i];
    out << Pad((static_cast<int>(i) == best ? "*" : " ") + r.policy, name_width)
        << Pad(Fmt("%.4f ± %.4f", r.bayes_risk.mean, r.bayes_risk.ci95), 20);
    if (wide) {
      for (const auto& a : r.agents) {
        out << Pad(Fmt("%.4f ± %.4f", a.error_rate.mean, a.error_rate.ci95), 20)
            << Pad(Fmt("%.2f ± %.2f", a.avg_samples.mean, a.avg_samples.ci95), 17);
      }
      out << Pad(Fmt("%.4f ± %.4f", r.team_error_rate.mean, r.team_error_rate.ci95), 20)
          << Pad(Fmt("%.4f%.0s", r.horizon_rate.mean, 0), 9);
    } else {
      out << Pad(Fmt("%.4f%.0s", r.team_error_rate.mean, 0), 11) << Pad(Fmt("%.2f%.0s", MeanSamplesPerAgent(r), 0), 14);
    }
    if (restricted) out << Pad(Fmt("%.4f%.0s", r.anomaly_missed_rate.mean, 0), 11);
    if (wide) out << Pad(r.centralized ? "raw" : std::to_string(r.message_bits), 9);
    out << Pad(r.centralized ? "(pooled)" : Fmt("%.1f%.0s", r.message_bits_per_episode, 0), 14);
    if (paired && static_cast<int>(i) != reference &&
        r.episode_bayes_risk.size() == rows[reference].episode_bayes_risk.size() && !r.episode_bayes_risk.empty()) {
      const MeanCi d = PairedDifference(r, rows[reference]);
      out << Fmt("%+.4f ± %.4f", d.mean, d.ci95);
    }
    out << "\n";
  }
  out << rows.front().episodes << " episodes per policy, common random numbers; ± = 95% CI";
  if (!wide) out << "; team error: P(some agent wrong); samples/agent: mean over agents; --wide: per agent";
  if (best >= 0) out << "; * = lowest Bayes risk";
  if (paired) {
    out << (by_best ? "; minus best: Bayes risk minus the best's"
                    : "; minus " + rows[reference].policy + ": Bayes risk minus its")
        << ", episode by episode (negative: better)";
  }
  out << "\n";
  return out.str();
}

nlohmann::json EvalResultsToJson(const EnvSpec& spec, const std::vector<EvalSummary>& rows, int64_t episodes,
                                 uint64_t seed, int reference) {
  nlohmann::json j;
  if (rows.size() == 1) {
    j = EvalSummaryToJson(rows[0]);
  } else {
    const int best = BestByBayesRisk(rows);
    j["episodes"] = episodes;
    j["sweep"] = nlohmann::json::array();
    for (const auto& r : rows) j["sweep"].push_back(EvalSummaryToJson(r));
    j["best"] = best;
    if (best >= 0) j["best_policy"] = rows[best].policy;
    if (reference >= 0) {
      j["paired_with"] = rows[reference].policy;
      for (size_t i = 0; i < rows.size(); ++i) {
        const MeanCi d = PairedDifference(rows[i], rows[reference]);
        j["sweep"][i]["minus_paired_with"] = d.mean;
        j["sweep"][i]["minus_paired_with_ci95"] = d.ci95;
      }
    }
  }
  j["seed"] = seed;
  j["scenario"] = spec.Describe();
  return j;
}

nlohmann::json EvalSummaryToJson(const EvalSummary& r) {
  nlohmann::json j;
  j["policy"] = r.policy;
  j["episodes"] = r.episodes;
  j["bayes_risk"] = r.bayes_risk.mean;
  j["bayes_risk_ci95"] = r.bayes_risk.ci95;
  nlohmann::json agents = nlohmann::json::array();
  for (const auto& a : r.agents) {
    agents.push_back({{"error_rate", a.error_rate.mean},
                      {"error_rate_ci95", a.error_rate.ci95},
                      {"avg_samples", a.avg_samples.mean},
                      {"avg_samples_ci95", a.avg_samples.ci95}});
  }
  j["agents"] = agents;
  j["team_error_rate"] = r.team_error_rate.mean;
  j["team_error_rate_ci95"] = r.team_error_rate.ci95;
  j["horizon_rate"] = r.horizon_rate.mean;
  j["anomaly_missed_rate"] = r.anomaly_missed_rate.mean;
  j["anomaly_missed_rate_ci95"] = r.anomaly_missed_rate.ci95;
  j["centralized"] = r.centralized;
  j["message_bits"] = r.message_bits;
  j["message_bits_per_episode"] = r.message_bits_per_episode;
  j["agent_steps"] = r.agent_steps;
  return j;
}

}  // namespace marla
