// The field's results file: one CSV row per scored episode, flushed as each ends, so a field
// that is killed loses at most the episode it was playing, and a restarted one resumes.
//
// Opening an existing file resumes it rather than overwriting it: its complete rows are kept
// and their episodes are not played again. Rows are checked against the run that resumes them,
// so a file written for another seed, scenario or replay is refused instead of mixed in.
#ifndef MARLA_FIELD_RESULTS_FILE_H_
#define MARLA_FIELD_RESULTS_FILE_H_

#include <cstdint>
#include <fstream>
#include <functional>
#include <set>
#include <stdexcept>
#include <string>
#include <vector>

namespace marla {

struct FieldEpisode;

// An existing results file that does not belong to this run; what() names the file, the line
// and the field.
class ResultsFileError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// The file's header and one row.
std::string FieldResultsHeader(int num_agents);
std::string FieldResultsRow(const FieldEpisode& episode);

class FieldResultsFile {
 public:
  // Opens `path` to append the rows of a team of `num_agents`. A missing or empty file gets the
  // header. An existing file must start with that header; its complete rows are kept, and a
  // torn last line (no newline: the field died writing it) is cut off. Each kept row must have
  // the header's fields, an episode `in_schedule` accepts and has not appeared before, and the
  // anomaly `anomaly_of(episode)` gives (the anomaly is drawn from the seed, or read from the
  // replay, so a row of another seed or replay disagrees with it on most episodes). Throws
  // ResultsFileError otherwise, std::runtime_error if the file cannot be read or written.
  FieldResultsFile(const std::string& path, int num_agents, const std::function<bool(int64_t)>& in_schedule,
                   const std::function<int(int64_t)>& anomaly_of);

  // The episodes the file already holds, and their Bayes risks in file order.
  const std::set<int64_t>& done() const { return done_; }
  const std::vector<double>& done_risks() const { return done_risks_; }

  // Appends the episode's row and flushes it.
  void Append(const FieldEpisode& episode);

 private:
  std::string path_;
  std::set<int64_t> done_;
  std::vector<double> done_risks_;
  std::ofstream out_;
};

}  // namespace marla

#endif  // MARLA_FIELD_RESULTS_FILE_H_
