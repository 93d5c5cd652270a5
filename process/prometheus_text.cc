#include "process/prometheus_text.h"

#include <algorithm>
#include <charconv>
#include <cmath>
#include <set>
#include <stdexcept>

namespace marla {
namespace {

bool IsNameStart(char c) { return (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || c == '_'; }
bool IsNameChar(char c) { return IsNameStart(c) || (c >= '0' && c <= '9'); }

void AppendLabels(std::string& out, const PromLabels& common, const PromLabels& own) {
  if (common.empty() && own.empty()) return;
  out += '{';
  bool first = true;
  for (const PromLabels* labels : {&common, &own}) {
    for (const auto& [name, value] : *labels) {
      if (!first) out += ',';
      first = false;
      out += name;
      out += "=\"";
      out += EscapePromLabelValue(value);
      out += '"';
    }
  }
  out += '}';
}

void CheckLabels(const std::string& family, const PromLabels& labels, std::set<std::string>& names) {
  for (const auto& [name, value] : labels) {
    if (!IsValidPromLabelName(name)) {
      throw std::invalid_argument("metric " + family + ": invalid label name \"" + name + "\"");
    }
    if (!names.insert(name).second) {
      throw std::invalid_argument("metric " + family + ": label \"" + name + "\" given twice on one sample");
    }
  }
}

}  // namespace

bool IsValidPromMetricName(std::string_view name) {
  if (name.empty() || !(IsNameStart(name[0]) || name[0] == ':')) return false;
  for (char c : name) {
    if (!IsNameChar(c) && c != ':') return false;
  }
  return true;
}

bool IsValidPromLabelName(std::string_view name) {
  if (name.empty() || !IsNameStart(name[0]) || name.substr(0, 2) == "__") return false;
  for (char c : name) {
    if (!IsNameChar(c)) return false;
  }
  return true;
}

std::string EscapePromLabelValue(std::string_view value) {
  std::string out;
  out.reserve(value.size());
  for (char c : value) {
    if (c == '\\') {
      out += "\\\\";
    } else if (c == '"') {
      out += "\\\"";
    } else if (c == '\n') {
      out += "\\n";
    } else {
      out += c;
    }
  }
  return out;
}

std::string EscapePromHelp(std::string_view help) {
  std::string out;
  out.reserve(help.size());
  for (char c : help) {
    if (c == '\\') {
      out += "\\\\";
    } else if (c == '\n') {
      out += "\\n";
    } else {
      out += c;
    }
  }
  return out;
}

std::string FormatPromValue(double value) {
  if (std::isnan(value)) return "NaN";
  if (std::isinf(value)) return value > 0 ? "+Inf" : "-Inf";
  char buf[64];
  // Counters are integers; print them as integers while a double holds them exactly, so the
  // file reads like the counters it came from ("1500000", not "1.5e+06").
  if (value == std::floor(value) && std::fabs(value) <= 9007199254740992.0) {
    auto [end, ec] = std::to_chars(buf, buf + sizeof buf, static_cast<long long>(value));
    return std::string(buf, end);
  }
  auto [end, ec] = std::to_chars(buf, buf + sizeof buf, value);  // shortest round-trip form
  return std::string(buf, end);
}

std::string RenderPromText(const std::vector<PromFamily>& families, const PromLabels& common_labels) {
  std::string out;
  std::set<std::string> family_names;
  for (const PromFamily& family : families) {
    if (!IsValidPromMetricName(family.name)) {
      throw std::invalid_argument("invalid metric name \"" + family.name + "\"");
    }
    if (!family_names.insert(family.name).second) {
      throw std::invalid_argument("metric " + family.name + " given twice (its samples must be one group)");
    }
    const bool counter = family.type == PromFamily::kCounter;
    const std::string_view suffix = "_total";
    if (counter && (family.name.size() <= suffix.size() ||
                    family.name.compare(family.name.size() - suffix.size(), suffix.size(), suffix) != 0)) {
      throw std::invalid_argument("counter " + family.name + " must be named *_total");
    }
    if (family.samples.empty()) continue;
    out += "# HELP " + family.name + " " + EscapePromHelp(family.help) + "\n";
    out += "# TYPE " + family.name + (counter ? " counter\n" : " gauge\n");
    std::set<std::string> label_sets;
    for (const PromSample& sample : family.samples) {
      std::set<std::string> names;
      CheckLabels(family.name, common_labels, names);
      CheckLabels(family.name, sample.labels, names);
      if (counter && !(sample.value >= 0)) {
        throw std::invalid_argument("counter " + family.name + " has the value " + FormatPromValue(sample.value));
      }
      std::string line = family.name;
      AppendLabels(line, common_labels, sample.labels);
      PromLabels sorted = common_labels;  // the same labels in another order are the same series
      sorted.insert(sorted.end(), sample.labels.begin(), sample.labels.end());
      std::sort(sorted.begin(), sorted.end());
      std::string key;
      AppendLabels(key, {}, sorted);
      if (!label_sets.insert(key).second) {
        throw std::invalid_argument("metric " + family.name + ": sample " + line + " given twice");
      }
      out += line + " " + FormatPromValue(sample.value) + "\n";
    }
  }
  return out;
}

PromFamily PromCounter(std::string name, std::string help, double value) {
  return {std::move(name), std::move(help), PromFamily::kCounter, {{{}, value}}};
}

PromFamily PromGauge(std::string name, std::string help, double value) {
  return {std::move(name), std::move(help), PromFamily::kGauge, {{{}, value}}};
}

}  // namespace marla
