#include "field/results_file.h"

#include <fcntl.h>
#include <sys/file.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <charconv>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "env/episode_draws.h"
#include "field/field_server.h"
#include "process/quoted.h"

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

std::string ErrnoText() { return std::strerror(errno); }

// Why agent k's declaration d cannot appear in a row, or "".
std::string DeclarationProblem(const EnvSpec& spec, int k, int32_t d) {
  if (d == kNoDeclaration) return "";
  if (d == kNotMine) return spec.declaration == NOT_MINE ? "" : "\"not mine\" (-1) needs declaration: NOT_MINE";
  if (d < 0 || d >= spec.num_processes) return "not a process 0.." + std::to_string(spec.num_processes - 1);
  if (spec.declaration == NOT_MINE && !spec.can_sample(k, d)) return "outside the agent's access set";
  return "";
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

FieldResultsFile::FieldResultsFile(const std::string& path, const EnvSpec& spec,
                                   const std::function<bool(int64_t)>& in_schedule,
                                   const std::function<int(int64_t)>& anomaly_of)
    : path_(path) {
  std::error_code ec;
  if (std::filesystem::exists(path, ec) && !std::filesystem::is_regular_file(path, ec)) {
    throw ResultsFileError("the results file " + path + " is not a regular file; choose another --results");
  }
  Lock();
  const std::string header = FieldResultsHeader(spec.num_agents);
  const std::string text = std::filesystem::exists(path) ? ReadAll(path) : "";
  const size_t header_end = text.find('\n');
  // Empty, or a header torn before its newline: the file holds no episode yet.
  const bool fresh = header_end == std::string::npos && (header + "\n").compare(0, text.size(), text) == 0;
  if (!fresh) {
    const std::string_view first = std::string_view(text).substr(0, header_end);
    if (first != header) {
      throw ResultsFileError("the results file " + path + " exists and its header is not that of a " +
                             std::to_string(spec.num_agents) + "-agent team (" + Quoted(header, 40) +
                             "); move it away or choose another --results");
    }
    CheckRows(text, header_end + 1, spec, in_schedule, anomaly_of);
  }
  file_.fd = ::open(path.c_str(), O_WRONLY | O_CREAT | O_APPEND | O_CLOEXEC | (fresh ? O_TRUNC : 0), 0644);
  if (file_.fd < 0) throw std::runtime_error("cannot write the results file " + path + ": " + ErrnoText());
  if (fresh) {
    const std::string line = header + "\n";
    if (::write(file_.fd, line.data(), line.size()) != static_cast<ssize_t>(line.size())) {
      throw std::runtime_error("cannot write the results file " + path + ": " + ErrnoText());
    }
  }
}

FieldResultsFile::OwnedFd::~OwnedFd() {
  if (fd >= 0) ::close(fd);  // for the lock file: releases the lock
}

void FieldResultsFile::Lock() {
  const std::string lock_path = path_ + ".lock";
  lock_.fd = ::open(lock_path.c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0644);
  if (lock_.fd < 0) throw std::runtime_error("cannot open the results file's lock " + lock_path + ": " + ErrnoText());
  if (::flock(lock_.fd, LOCK_EX | LOCK_NB) != 0) {
    const int error = errno;
    std::string holder(256, '\0');
    const ssize_t n = ::pread(lock_.fd, holder.data(), holder.size(), 0);
    holder.resize(n > 0 ? static_cast<size_t>(n) : 0);
    while (!holder.empty() && holder.back() == '\n') holder.pop_back();
    ::close(lock_.fd);
    lock_.fd = -1;
    if (error == EWOULDBLOCK) {
      throw ResultsFileError("the results file " + path_ + " is in use by another marla-field (" +
                             (holder.empty() ? std::string("holder unknown") : Quoted(holder, 120)) + ", lock " +
                             lock_path + "); stop it first or choose another --results");
    }
    throw std::runtime_error("cannot lock " + lock_path + ": " + std::strerror(error));
  }
  char host[256] = "?";
  ::gethostname(host, sizeof host - 1);
  const std::string holder = "pid " + std::to_string(::getpid()) + " on " + host + "\n";
  if (::ftruncate(lock_.fd, 0) != 0 || ::pwrite(lock_.fd, holder.data(), holder.size(), 0) < 0) {
    // The lock holds without the note; only the name of the holder in a refusal is lost.
  }
}

void FieldResultsFile::CheckRows(const std::string& text, size_t begin, const EnvSpec& spec,
                                 const std::function<bool(int64_t)>& in_schedule,
                                 const std::function<int(int64_t)>& anomaly_of) {
  const int num_agents = spec.num_agents;
  const std::string header = FieldResultsHeader(num_agents);
  const std::vector<std::string_view> names = SplitFields(header);  // views into `header`
  size_t line_number = 1;
  for (size_t end; (end = text.find('\n', begin)) != std::string::npos; begin = end + 1) {
    ++line_number;
    const std::string where = path_ + ":" + std::to_string(line_number) + ": ";
    const std::string_view line = std::string_view(text).substr(begin, end - begin);
    const std::vector<std::string_view> fields = SplitFields(line);
    if (fields.size() != names.size()) {
      throw ResultsFileError(where + "expected " + std::to_string(names.size()) + " fields (the header's), got " +
                             std::to_string(fields.size()));
    }
    const auto refuse = [&](size_t i, const std::string& why) {
      throw ResultsFileError(where + std::string(names[i]) + " = " + Quoted(fields[i]) + ": " + why);
    };
    const auto integer = [&](size_t i, int64_t low, int64_t high, const std::string& what) {
      int64_t value = 0;
      if (!ParseNumber(fields[i], value) || value < low || value > high) {
        refuse(i, "not " + what + " (" + std::to_string(low) + ".." + std::to_string(high) + ")");
      }
      return value;
    };
    FieldEpisode e;
    if (!ParseNumber(fields[0], e.episode) || !in_schedule(e.episode)) {
      refuse(0, "not among the episodes this run plays (--episodes, --replay)");
    }
    if (done_.count(e.episode)) {
      throw ResultsFileError(where + "episode = " + std::to_string(e.episode) + ": a second row for it");
    }
    const int anomaly = anomaly_of(e.episode);
    if (!ParseNumber(fields[1], e.anomaly) || e.anomaly != anomaly) {
      refuse(1, "episode " + std::to_string(e.episode) + " of this run has anomaly " + std::to_string(anomaly) +
                    ", so the file was written with another --seed, scenario or --replay");
    }
    // An agent samples at most once a round and stops by round horizon + 1.
    e.rounds = static_cast<int>(integer(2, 0, int64_t{spec.horizon} + 1, "a number of rounds"));
    for (int k = 0; k < num_agents; ++k) {
      const size_t at = 6 + 3 * static_cast<size_t>(k);
      e.samples.push_back(static_cast<int>(integer(at, 0, std::min(spec.horizon, e.rounds), "a sample count")));
      int32_t d = 0;
      if (!ParseNumber(fields[at + 1], d)) refuse(at + 1, "not a declaration");
      if (const std::string problem = DeclarationProblem(spec, k, d); !problem.empty()) refuse(at + 1, problem);
      e.declarations.push_back(d);
      e.out.push_back(static_cast<uint8_t>(integer(at + 2, 0, 1, "0 or 1")));
      if (!e.out.back() && d == kNoDeclaration) {
        refuse(at + 1, "no declaration from an agent that stayed to the end of the episode (out_" + std::to_string(k) +
                           " = 0)");
      }
    }
    e.score = ScoreEpisode(spec, e.anomaly, e.samples, e.declarations);
    const std::string expected = FieldResultsRow(e);
    if (expected != line) {
      const std::vector<std::string_view> want = SplitFields(expected);
      for (size_t i = 0; i < want.size(); ++i) {
        if (want[i] != fields[i]) {
          refuse(i, "the field writes " + Quoted(want[i]) + " for this row" +
                        (i >= 3 && i <= 5 ? " (recomputed from its samples and declarations)" : ""));
        }
      }
    }
    done_.insert(e.episode);
    done_risks_.push_back(e.score.bayes_risk);
  }
  if (begin < text.size()) std::filesystem::resize_file(path_, begin);  // the torn last row
}

void FieldResultsFile::Append(const FieldEpisode& episode) {
  const std::string line = FieldResultsRow(episode) + "\n";
  struct stat st {};
  const off_t before = ::fstat(file_.fd, &st) == 0 ? st.st_size : -1;
  size_t done = 0;
  while (done < line.size()) {
    const ssize_t n = ::write(file_.fd, line.data() + done, line.size() - done);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) {
      const std::string error = n < 0 ? ErrnoText() : "nothing written";
      if (before >= 0 && ::ftruncate(file_.fd, before) != 0) {
        // The torn row stays; a field resuming the file cuts it.
      }
      throw std::runtime_error("cannot write episode " + std::to_string(episode.episode) + " to the results file " +
                               path_ + ": " + error + "; the episodes before it are kept, and a field started again " +
                               "on the file plays the rest");
    }
    done += static_cast<size_t>(n);
  }
}

}  // namespace marla
