#include "env/scenario_identity.h"

#include <cstdio>
#include <map>
#include <vector>

#include "process/quoted.h"

namespace marla {
namespace {

std::string Number(double value) {
  char text[40];
  std::snprintf(text, sizeof text, "%.17g", value);
  return text;
}

std::string List(const std::vector<double>& values) {
  std::string out;
  for (size_t i = 0; i < values.size(); ++i) out += (i ? "," : "") + Number(values[i]);
  return out;
}

// The identity's lines as (name, value), in order.
std::vector<std::pair<std::string_view, std::string_view>> Lines(std::string_view identity) {
  std::vector<std::pair<std::string_view, std::string_view>> lines;
  while (!identity.empty()) {
    const size_t end = identity.find('\n');
    const std::string_view line = identity.substr(0, end);
    const size_t equals = line.find('=');
    lines.emplace_back(line.substr(0, equals),
                       equals == std::string_view::npos ? std::string_view() : line.substr(equals + 1));
    if (end == std::string_view::npos) break;
    identity.remove_prefix(end + 1);
  }
  return lines;
}

}  // namespace

std::string ScenarioIdentity(const EnvSpec& spec) {
  std::string access;
  for (size_t k = 0; k < spec.access.size(); ++k) {
    access += k ? "|" : "";
    for (size_t i = 0; i < spec.access[k].size(); ++i) access += (i ? "," : "") + std::to_string(spec.access[k][i]);
  }
  const std::pair<const char*, std::string> fields[] = {
      {"num_processes", std::to_string(spec.num_processes)},
      {"num_agents", std::to_string(spec.num_agents)},
      {"anomaly_mean", Number(spec.anomaly_mean)},
      {"noise_std", Number(spec.noise_std)},
      {"sampling_cost", Number(spec.sampling_cost)},
      {"terminal_cost", List(spec.terminal_cost)},
      {"horizon", std::to_string(spec.horizon)},
      {"horizon_penalty", Number(spec.horizon_penalty)},
      {"messages", MessageScheme_Name(spec.messages)},
      {"declaration", DeclarationRule_Name(spec.declaration)},
      {"access", access},
      {"prior", List(spec.prior)},
      {"peer_sample_counts", spec.peer_sample_counts ? "true" : "false"},
      {"peer_evidence", spec.has_peer_evidence() ? "true" : "false"},
      {"peer_evidence_echo", spec.has_peer_evidence() && spec.peer_evidence_echo ? "true" : "false"},
      {"channel_loss", Number(spec.channel_loss)},
      {"channel_delay", std::to_string(spec.channel_delay)},
  };
  std::string identity;
  for (const auto& [name, value] : fields) identity += std::string(name) + "=" + value + "\n";
  // Only where it means something, so the identities of the other schemes stay as they were.
  if (spec.messages == QUANTIZED_EVIDENCE) identity += "evidence_bits=" + std::to_string(spec.evidence_bits) + "\n";
  if (spec.messages == LEARNED_SYMBOLS) identity += "symbol_bits=" + std::to_string(spec.symbol_bits) + "\n";
  if (spec.own_last_sample) identity += "own_last_sample=true\n";
  if (spec.symbols_after_sample) identity += "symbols_after_sample=true\n";
  if (spec.has_pooled_code_view()) identity += "pooled_code_view=true\n";
  return identity;
}

std::string ScenarioDifference(std::string_view ours, std::string_view theirs, const std::string& ours_name,
                               const std::string& theirs_name) {
  if (ours == theirs) return "";
  const auto mine = Lines(ours), other = Lines(theirs);
  std::map<std::string_view, std::string_view> other_by_name(other.begin(), other.end());
  std::string differences;
  const auto add = [&differences](const std::string& text) { differences += (differences.empty() ? "" : "; ") + text; };
  for (const auto& [name, value] : mine) {
    const auto it = other_by_name.find(name);
    if (it == other_by_name.end()) {
      add(std::string(name) + ": " + theirs_name + " scenario does not give it");
    } else if (it->second != value) {
      add(std::string(name) + ": " + ours_name + " is " + Quoted(value, 80) + ", " + theirs_name + " " +
          Quoted(it->second, 80));
    }
    if (differences.size() > 1000) return differences + "; ...";  // a hostile identity: enough said
  }
  if (differences.empty()) {
    return theirs_name + " scenario has fields " + ours_name + " does not (" + Quoted(theirs, 80) + ")";
  }
  return differences;
}

}  // namespace marla
