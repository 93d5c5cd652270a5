#include "field/results_file.h"

#include <charconv>
#include <cmath>
#include <filesystem>
#include <sstream>

#include "field/field_server.h"

namespace marla {
namespace {

std::vector<std::string_view> SplitFields(std::string_view line) {
  std::vector<std::string_view> fields;
  size_t begin = 0;
  while (true) {
    const size_t comma = line.find(',', begin);
    fields.push_back(line.substr(begin, comma == std::string_view::npos ? std::string_view::npos : comma - begin));
    if (comma == std::string_view::npos) return fields;
    begin = comma + 1;
  }
}

// The whole of `text` as a number (from_chars: no locale, no leading space or '+').
template <typename T>
bool ParseNumber(std::string_view text, T& value) {
  const auto [end, error] = std::from_chars(text.data(), text.data() + text.size(), value);
  return error == std::errc() && end == text.data() + text.size() && !text.empty();
}

std::string ReadAll(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw std::runtime_error("cannot read the results file " + path);
  std::ostringstream text;
  text << in.rdbuf();
  return text.str();
}

}  // namespace

std::string FieldResultsHeader(int num_agents) {
  std::string header = "episode,anomaly,rounds,total_samples,wrong,bayes_risk";
  for (int k = 0; k < num_agents; ++k) {
    const std::string a = std::to_string(k);
    header += ",samples_" + a + ",declaration_" + a + ",out_" + a;
  }
  return header;
}

std::string FieldResultsRow(const FieldEpisode& e) {
  std::ostringstream row;
  row.precision(17);
  row << e.episode << ',' << e.anomaly << ',' << e.rounds << ',' << e.score.total_samples << ',' << e.score.wrong << ','
      << e.score.bayes_risk;
  for (size_t k = 0; k < e.samples.size(); ++k) {
    row << ',' << e.samples[k] << ',' << e.declarations[k] << ',' << static_cast<int>(e.out[k]);
  }
  return row.str();
}

FieldResultsFile::FieldResultsFile(const std::string& path, int num_agents,
                                   const std::function<bool(int64_t)>& in_schedule,
                                   const std::function<int(int64_t)>& anomaly_of)
    : path_(path) {
  const std::string header = FieldResultsHeader(num_agents);
  const std::string text = std::filesystem::exists(path) ? ReadAll(path) : "";
  const size_t header_end = text.find('\n');
  // Empty, or a header torn before its newline: the file holds no episode yet.
  const bool fresh = header_end == std::string::npos && (header + "\n").compare(0, text.size(), text) == 0;
  if (!fresh) {
    const std::string_view first = std::string_view(text).substr(0, header_end);
    if (first != header) {
      throw ResultsFileError("the results file " + path + " exists and its header is not that of a " +
                             std::to_string(num_agents) + "-agent team (\"" + header.substr(0, 40) +
                             "...\"); move it away or choose another --results");
    }
    const size_t fields_expected = 6 + 3 * static_cast<size_t>(num_agents);
    size_t begin = header_end + 1, line_number = 1;
    for (size_t end; (end = text.find('\n', begin)) != std::string::npos; begin = end + 1) {
      ++line_number;
      const std::string where = path + ":" + std::to_string(line_number) + ": ";
      const std::vector<std::string_view> fields = SplitFields(std::string_view(text).substr(begin, end - begin));
      int64_t episode = 0;
      int anomaly = 0;
      double risk = 0.0;
      if (fields.size() != fields_expected) {
        throw ResultsFileError(where + "expected " + std::to_string(fields_expected) + " fields (the header's), got " +
                               std::to_string(fields.size()));
      }
      if (!ParseNumber(fields[0], episode) || !in_schedule(episode)) {
        throw ResultsFileError(where + "episode = \"" + std::string(fields[0]) +
                               "\": not among the episodes this run plays (--episodes, --replay)");
      }
      if (!done_.insert(episode).second) {
        throw ResultsFileError(where + "episode = " + std::to_string(episode) + ": a second row for it");
      }
      if (!ParseNumber(fields[1], anomaly) || anomaly != anomaly_of(episode)) {
        throw ResultsFileError(where + "anomaly = \"" + std::string(fields[1]) + "\": episode " +
                               std::to_string(episode) + " of this run has anomaly " +
                               std::to_string(anomaly_of(episode)) +
                               ", so the file was written with another --seed, scenario or --replay");
      }
      if (!ParseNumber(fields[5], risk) || !std::isfinite(risk)) {
        throw ResultsFileError(where + "bayes_risk = \"" + std::string(fields[5]) + "\": not a finite number");
      }
      done_risks_.push_back(risk);
    }
    if (begin < text.size()) std::filesystem::resize_file(path, begin);  // the torn last row
  }
  out_.open(path, fresh ? std::ios::trunc : std::ios::app);
  if (!out_) throw std::runtime_error("cannot write the results file " + path);
  if (fresh) out_ << header << "\n" << std::flush;
}

void FieldResultsFile::Append(const FieldEpisode& episode) {
  out_ << FieldResultsRow(episode) << "\n" << std::flush;
  if (!out_) throw std::runtime_error("cannot write the results file " + path_);
}

}  // namespace marla
