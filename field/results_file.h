// The field's results file: one CSV row per scored episode, flushed as each ends, so a field
// that is killed loses at most the episode it was playing, and a restarted one resumes.
//
// Opening an existing file resumes it rather than overwriting it: its complete rows are kept
// and their episodes are not played again. Every row is checked against what this field would
// have written for it, so a file written for another seed, scenario or replay, or edited, is
// refused instead of mixed in, and the summary is computed from the checked rows.
//
// One field at a time: the file is locked (flock on PATH.lock, which names the holder) for as
// long as it is open, so a second field on the same file is refused instead of interleaving
// rows with the first.
#ifndef MARLA_FIELD_RESULTS_FILE_H_
#define MARLA_FIELD_RESULTS_FILE_H_

#include <cstdint>
#include <functional>
#include <set>
#include <stdexcept>
#include <string>
#include <vector>

#include "env/env_spec.h"

namespace marla {

struct FieldEpisode;

// An existing results file that does not belong to this run, or is in use; what() names the
// file, and for a row the line and the field.
class ResultsFileError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// The file's header and one row.
std::string FieldResultsHeader(int num_agents);
std::string FieldResultsRow(const FieldEpisode& episode);

class FieldResultsFile {
 public:
  // Opens `path` to append the rows of `spec`'s team. A missing or empty file gets the header.
  // An existing file must be a regular file that starts with that header; its complete rows are
  // kept, and a torn last line (no newline: the field died writing it) is cut off. Each kept row
  // must have an episode `in_schedule` accepts and has not appeared before, the anomaly
  // `anomaly_of(episode)` gives (drawn from the seed, or read from the replay, so a row of
  // another seed or replay disagrees with it on most episodes), samples, declarations and "out"
  // flags the scenario allows, and be, character for character, the row this field writes for
  // those values (total_samples, wrong and bayes_risk recomputed). Throws ResultsFileError
  // otherwise or when another field holds the file, std::runtime_error if it cannot be read or
  // written.
  FieldResultsFile(const std::string& path, const EnvSpec& spec, const std::function<bool(int64_t)>& in_schedule,
                   const std::function<int(int64_t)>& anomaly_of);
  FieldResultsFile(const FieldResultsFile&) = delete;
  FieldResultsFile& operator=(const FieldResultsFile&) = delete;

  // The episodes the file already holds, and their Bayes risks (recomputed) in file order.
  const std::set<int64_t>& done() const { return done_; }
  const std::vector<double>& done_risks() const { return done_risks_; }

  // Appends the episode's row and flushes it. A write that fails (a full disk) leaves the file
  // as it was before the row and throws std::runtime_error naming the file and the error; the
  // rows before it are kept, and a field started again on the file resumes from them.
  void Append(const FieldEpisode& episode);

 private:
  void Lock();
  void CheckRows(const std::string& text, size_t begin, const EnvSpec& spec,
                 const std::function<bool(int64_t)>& in_schedule, const std::function<int(int64_t)>& anomaly_of);

  // Closed when the object goes, or when its constructor throws (a refused file must not stay
  // locked by the field that refused it).
  struct OwnedFd {
    int fd = -1;
    OwnedFd() = default;
    OwnedFd(const OwnedFd&) = delete;
    OwnedFd& operator=(const OwnedFd&) = delete;
    ~OwnedFd();
  };

  std::string path_;
  OwnedFd lock_, file_;
  std::set<int64_t> done_;
  std::vector<double> done_risks_;
};

}  // namespace marla

#endif  // MARLA_FIELD_RESULTS_FILE_H_
