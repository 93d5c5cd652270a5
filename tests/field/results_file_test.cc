#include "field/results_file.h"

#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <string>

#include "field/field_server.h"
#include "tests/test_util.h"

namespace marla {
namespace {

using testing::ReadTextFile;

// Episode n of this test's "run" has anomaly n % 3; it plays episodes 0 .. 9.
int AnomalyOf(int64_t n) { return static_cast<int>(n % 3); }
bool InSchedule(int64_t n) { return n >= 0 && n < 10; }

FieldEpisode Episode(int64_t n, int anomaly, double risk) {
  FieldEpisode e;
  e.episode = n;
  e.anomaly = anomaly;
  e.rounds = 4;
  e.samples = {3, 4};
  e.declarations = {anomaly, anomaly};
  e.out = {0, 0};
  e.score.total_samples = 7;
  e.score.bayes_risk = risk;
  return e;
}

std::string Refusal(const std::string& path) {
  try {
    FieldResultsFile file(path, 2, InSchedule, AnomalyOf);
  } catch (const ResultsFileError& e) {
    return e.what();
  }
  return "";
}

TEST(FieldResultsFileTest, AReopenedFileKeepsItsRowsCutsATornOneAndAppends) {
  const auto dir = testing::TempDir("results-file", true);
  const std::string path = (dir / "results.csv").string();
  {
    FieldResultsFile file(path, 2, InSchedule, AnomalyOf);
    EXPECT_TRUE(file.done().empty());
    file.Append(Episode(0, 0, 0.25));
    file.Append(Episode(1, 1, 1.5));
  }
  const std::string two_rows = ReadTextFile(path);
  EXPECT_EQ(two_rows.substr(0, two_rows.find('\n')), FieldResultsHeader(2));
  std::ofstream(path, std::ios::app) << "2,2,4,7,0,0.0";  // killed while writing episode 2's row
  {
    FieldResultsFile file(path, 2, InSchedule, AnomalyOf);
    EXPECT_EQ(file.done(), (std::set<int64_t>{0, 1}));
    EXPECT_EQ(file.done_risks(), (std::vector<double>{0.25, 1.5}));
    EXPECT_EQ(ReadTextFile(path), two_rows) << "the torn row was not cut off";
    file.Append(Episode(2, 2, 0.5));
  }
  EXPECT_EQ(ReadTextFile(path), two_rows + FieldResultsRow(Episode(2, 2, 0.5)) + "\n");
  // A header torn before its newline is a file with no episode in it.
  std::ofstream(path, std::ios::trunc) << FieldResultsHeader(2).substr(0, 12);
  FieldResultsFile fresh(path, 2, InSchedule, AnomalyOf);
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
  EXPECT_EQ(with_rows("0,0,4,7,0,0.25,3,0,0,4,0,0\n1,1,4,7,0,1.5,3,1,0,4,1,0\n"), "");
  EXPECT_NE(with_rows("0,0,4,7,0,0.25,3,0,0,4,0,0\n1,2,4,7,0,1.5,3,1,0,4,1,0\n")
                .find(path + ":3: anomaly = \"2\": episode 1 of this run has anomaly 1"),
            std::string::npos);
  EXPECT_NE(with_rows("12,0,4,7,0,0.25,3,0,0,4,0,0\n").find(":2: episode = \"12\""), std::string::npos);
  EXPECT_NE(with_rows("0,0,4,7,0,0.25,3,0,0,4,0,0\n0,0,4,7,0,0.25,3,0,0,4,0,0\n").find(":3: episode = 0: a second row"),
            std::string::npos);
  EXPECT_NE(with_rows("0,0,4,7,0,nan,3,0,0,4,0,0\n").find("bayes_risk = \"nan\""), std::string::npos);
  EXPECT_NE(with_rows("0,0,4,7,0,0.25,3,0,0\n").find(":2: expected 12 fields (the header's), got 9"),
            std::string::npos);
  std::ofstream(path, std::ios::trunc) << FieldResultsHeader(3) << "\n";
  EXPECT_NE(Refusal(path).find("its header is not that of a 2-agent team"), std::string::npos);
  // A refused file is left as it was.
  EXPECT_EQ(ReadTextFile(path), FieldResultsHeader(3) + "\n");
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace marla
