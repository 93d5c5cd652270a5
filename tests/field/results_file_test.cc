#include "field/results_file.h"

#include <gtest/gtest.h>
#include <signal.h>
#include <sys/resource.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <string>

#include "env/episode_draws.h"
#include "field/field_server.h"
#include "tests/test_util.h"

namespace marla {
namespace {

using testing::ReadTextFile;

// Episode n of this test's "run" has anomaly n % 3; it plays episodes 0 .. 9 of a 2-agent team.
int AnomalyOf(int64_t n) { return static_cast<int>(n % 3); }
bool InSchedule(int64_t n) { return n >= 0 && n < 10; }
const EnvSpec& Spec() {
  static const EnvSpec spec = testing::SpecFromText("num_processes: 4 agent { } agent { } sampling_cost: 0.01");
  return spec;
}

// An episode as the field scores it: agent 0 declares `first`, agent 1 the anomaly.
FieldEpisode Episode(int64_t n, int first) {
  FieldEpisode e;
  e.episode = n;
  e.anomaly = AnomalyOf(n);
  e.rounds = 5;
  e.samples = {3, 4};
  e.declarations = {first, e.anomaly};
  e.out = {0, 0};
  e.score = ScoreEpisode(Spec(), e.anomaly, e.samples, e.declarations);
  return e;
}
std::string Row(int64_t n, int first) { return FieldResultsRow(Episode(n, first)) + "\n"; }

std::string Refusal(const std::string& path) {
  try {
    FieldResultsFile file(path, Spec(), InSchedule, AnomalyOf);
  } catch (const ResultsFileError& e) {
    return e.what();
  }
  return "";
}

TEST(FieldResultsFileTest, AReopenedFileKeepsItsRowsCutsATornOneAndAppends) {
  const auto dir = testing::TempDir("results-file", true);
  const std::string path = (dir / "results.csv").string();
  {
    FieldResultsFile file(path, Spec(), InSchedule, AnomalyOf);
    EXPECT_TRUE(file.done().empty());
    file.Append(Episode(0, 0));
    file.Append(Episode(1, 3));  // agent 0 wrong
  }
  const std::string two_rows = ReadTextFile(path);
  EXPECT_EQ(two_rows.substr(0, two_rows.find('\n')), FieldResultsHeader(2));
  std::ofstream(path, std::ios::app) << "2,2,4,7,0,0.0";  // killed while writing episode 2's row
  {
    FieldResultsFile file(path, Spec(), InSchedule, AnomalyOf);
    EXPECT_EQ(file.done(), (std::set<int64_t>{0, 1}));
    EXPECT_EQ(file.done_risks(), (std::vector<double>{Episode(0, 0).score.bayes_risk, Episode(1, 3).score.bayes_risk}));
    EXPECT_EQ(ReadTextFile(path), two_rows) << "the torn row was not cut off";
    file.Append(Episode(2, 2));
  }
  EXPECT_EQ(ReadTextFile(path), two_rows + Row(2, 2));
  // A header torn before its newline is a file with no episode in it.
  std::ofstream(path, std::ios::trunc) << FieldResultsHeader(2).substr(0, 12);
  FieldResultsFile fresh(path, Spec(), InSchedule, AnomalyOf);
  EXPECT_TRUE(fresh.done().empty());
  EXPECT_EQ(ReadTextFile(path), FieldResultsHeader(2) + "\n");
  std::filesystem::remove_all(dir);
}

TEST(FieldResultsFileTest, AFileOfAnotherRunIsRefusedNamingLineAndField) {
  const auto dir = testing::TempDir("results-file-refused", true);
  const std::string path = (dir / "results.csv").string();
  const std::string header = FieldResultsHeader(2) + "\n";
  const auto with_rows = [&](const std::string& rows) {
    std::ofstream(path, std::ios::trunc) << header << rows;
    return Refusal(path);
  };
  EXPECT_EQ(with_rows(Row(0, 0) + Row(1, 3)), "");
  std::string other_seed = Row(1, 3);
  other_seed.replace(0, 3, "1,2");
  EXPECT_NE(with_rows(Row(0, 0) + other_seed).find(path + ":3: anomaly = \"2\": episode 1 of this run has anomaly 1"),
            std::string::npos);
  EXPECT_NE(with_rows("12" + Row(0, 0).substr(1)).find(":2: episode = \"12\""), std::string::npos);
  EXPECT_NE(with_rows(Row(0, 0) + Row(0, 0)).find(":3: episode = 0: a second row"), std::string::npos);
  EXPECT_NE(with_rows("0,0,4,7,0,0.25,3,0,0\n").find(":2: expected 12 fields (the header's), got 9"),
            std::string::npos);
  std::ofstream(path, std::ios::trunc) << FieldResultsHeader(3) << "\n";
  EXPECT_NE(Refusal(path).find("its header is not that of a 2-agent team"), std::string::npos);
  // A refused file is left as it was.
  EXPECT_EQ(ReadTextFile(path), FieldResultsHeader(3) + "\n");
  std::filesystem::remove_all(dir);
}

// Rows a field could not have written: each is refused naming the field, so a hostile or edited
// file cannot put a made-up Bayes risk into the summary (it is recomputed from the row anyway).
TEST(FieldResultsFileTest, EveryFieldOfARowIsCheckedAgainstWhatTheFieldWrites) {
  const auto dir = testing::TempDir("results-file-hostile", true);
  const std::string path = (dir / "results.csv").string();
  const auto refusal_of = [&](const std::string& row) {
    std::ofstream(path, std::ios::trunc) << FieldResultsHeader(2) << "\n" << row << "\n";
    return Refusal(path);
  };
  const std::string good = FieldResultsRow(Episode(0, 0));  // 0,0,5,7,0,<risk>,3,0,0,4,0,0
  EXPECT_EQ(refusal_of(good), "");
  const std::string risk = good.substr(0, good.find(",3,0,0,4")).substr(10);
  const std::pair<std::string, std::string> hostile[] = {
      {"0,0,5,7,0,-1e308,3,0,0,4,0,0", "bayes_risk = \"-1e308\": the field writes \"" + risk + "\""},
      {"0,0,5,7,0," + risk + ",x,0,0,4,0,0", "samples_0 = \"x\": not a sample count"},
      {"0,0,5,9,0," + risk + ",3,0,0,4,0,0", "total_samples = \"9\": the field writes \"7\""},
      {"0,0,5,7,1," + risk + ",3,0,0,4,0,0", "wrong = \"1\": the field writes \"0\""},
      {"0,0,5,7,0," + risk + ",3,7,0,4,0,0", "declaration_0 = \"7\": not a process 0..3"},
      {"0,0,5,7,0," + risk + ",3,-1,0,4,0,0", "declaration_0 = \"-1\": \"not mine\""},
      {"0,0,5,7,0," + risk + ",3,-3,0,4,0,0", "declaration_0 = \"-3\": no declaration"},
      {"0,0,5,7,0," + risk + ",3,0,2,4,0,0", "out_0 = \"2\": not 0 or 1"},
      {"0,0,2,7,0," + risk + ",3,0,0,4,0,0", "samples_0 = \"3\": not a sample count (0..2)"},
      {"0,0,302,7,0," + risk + ",3,0,0,4,0,0", "rounds = \"302\": not a number of rounds (0..301)"},
      {"0,0,05,7,0," + risk + ",3,0,0,4,0,0", "rounds = \"05\": the field writes \"5\""},
      {"0,0,5,7,0," + risk + ",3,0,0,4,0,0\x1B[2J", "out_1 = \"0\\x1B[2J\""},
  };
  for (const auto& [row, expected] : hostile) {
    const std::string refusal = refusal_of(row);
    EXPECT_NE(refusal.find(path + ":2: " + expected), std::string::npos) << row << "\ngave: " << refusal;
  }
  std::filesystem::remove_all(dir);
}

TEST(FieldResultsFileTest, ASecondFieldOnTheFileIsRefusedNamingTheHolder) {
  const auto dir = testing::TempDir("results-file-lock", true);
  const std::string path = (dir / "results.csv").string();
  {
    FieldResultsFile first(path, Spec(), InSchedule, AnomalyOf);
    first.Append(Episode(0, 0));
    const std::string refusal = Refusal(path);
    EXPECT_NE(refusal.find("the results file " + path + " is in use by another marla-field (\"pid " +
                           std::to_string(::getpid()) + " on "),
              std::string::npos)
        << refusal;
    first.Append(Episode(1, 1));
  }
  // The holder gone, the file opens again with both rows.
  FieldResultsFile again(path, Spec(), InSchedule, AnomalyOf);
  EXPECT_EQ(again.done(), (std::set<int64_t>{0, 1}));
  std::filesystem::remove_all(dir);
}

TEST(FieldResultsFileTest, ADeviceOrDirectoryIsNotAResultsFile) {
  EXPECT_NE(Refusal("/dev/zero").find("/dev/zero is not a regular file"), std::string::npos);
  const auto dir = testing::TempDir("results-file-dir", true);
  EXPECT_NE(Refusal(dir.string()).find("is not a regular file"), std::string::npos);
  std::filesystem::remove_all(dir);
}

// A disk that fills while a row is appended (here: the file-size limit, which fails the write
// as a full disk does) leaves the rows before it, no torn row, and a message naming the file.
TEST(FieldResultsFileTest, AFailedAppendKeepsTheRowsBeforeItAndSaysWhy) {
  const auto dir = testing::TempDir("results-file-full", true);
  const std::string path = (dir / "results.csv").string();
  FieldResultsFile file(path, Spec(), InSchedule, AnomalyOf);
  file.Append(Episode(0, 0));
  const std::string before = ReadTextFile(path);
  rlimit saved{};
  ASSERT_EQ(::getrlimit(RLIMIT_FSIZE, &saved), 0);
  const auto previous = ::signal(SIGXFSZ, SIG_IGN);
  rlimit small = saved;
  small.rlim_cur = before.size() + 10;  // room for part of the next row only
  ASSERT_EQ(::setrlimit(RLIMIT_FSIZE, &small), 0);
  std::string error;
  try {
    file.Append(Episode(1, 1));
  } catch (const std::runtime_error& e) {
    error = e.what();
  }
  ::setrlimit(RLIMIT_FSIZE, &saved);
  ::signal(SIGXFSZ, previous);
  EXPECT_NE(error.find("cannot write episode 1 to the results file " + path), std::string::npos) << error;
  EXPECT_EQ(ReadTextFile(path), before);
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace marla
