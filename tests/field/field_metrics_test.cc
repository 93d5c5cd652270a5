#include "field/field_metrics.h"

#include <gtest/gtest.h>

#include <filesystem>
#include <string>

#include "tests/test_util.h"

namespace marla {
namespace {

TEST(FieldMetricsTest, TheFileHoldsTheCountersLabelledWithItsName) {
  const auto dir = testing::TempDir("field-metrics", true);
  const std::string path = (dir / "team-a.prom").string();
  FieldReport report;
  report.rounds = 1234;
  report.resumed = 3;
  report.agent_timeouts = 2;
  report.refused = 5;
  FieldMetricsSnapshot snapshot;
  snapshot.report = &report;
  snapshot.planned = 40;
  snapshot.agents = 2;
  snapshot.seated = 1;
  snapshot.agent_out = {0, 2};
  FieldMetricsFile file(path);
  EXPECT_TRUE(file.Due());
  file.Write(snapshot);
  EXPECT_FALSE(file.Due());
  std::string text = testing::ReadTextFile(path);
  EXPECT_NE(text.find("marla_field_rounds_total{field=\"team-a\"} 1234\n"), std::string::npos) << text;
  EXPECT_NE(text.find("marla_field_agent_out_episodes_total{field=\"team-a\",agent=\"1\"} 2\n"), std::string::npos);
  EXPECT_NE(text.find("marla_field_agents_seated{field=\"team-a\"} 1\n"), std::string::npos);
  EXPECT_NE(text.find("marla_field_finished{field=\"team-a\"} 0\n"), std::string::npos);
  EXPECT_EQ(text.find("marla_field_bayes_risk"), std::string::npos) << "a mean of no episode was written";
  snapshot.episodes = 20;
  snapshot.bayes_risk = {0.75, 0.125};
  snapshot.finished = true;
  file.Write(snapshot);
  text = testing::ReadTextFile(path);
  EXPECT_NE(text.find("marla_field_episodes_total{field=\"team-a\"} 20\n"), std::string::npos) << text;
  EXPECT_NE(text.find("marla_field_bayes_risk{field=\"team-a\"} 0.75\n"), std::string::npos);
  EXPECT_NE(text.find("marla_field_bayes_risk_ci95{field=\"team-a\"} 0.125\n"), std::string::npos);
  EXPECT_NE(text.find("marla_field_finished{field=\"team-a\"} 1\n"), std::string::npos);
  std::filesystem::remove_all(dir);
}

TEST(FieldMetricsTest, AFailedWriteIsCountedNotThrown) {
  FieldReport report;
  FieldMetricsSnapshot snapshot;
  snapshot.report = &report;
  const auto dir = testing::TempDir("field-metrics-fail", true);
  FieldMetricsFile file((dir / "missing-dir" / "x.prom").string());
  EXPECT_NO_THROW(file.Write(snapshot));
  std::filesystem::create_directories(dir / "missing-dir");
  file.Write(snapshot);
  EXPECT_NE(testing::ReadTextFile(dir / "missing-dir" / "x.prom")
                .find("marla_field_metrics_write_failures_total{field=\"x\"} 1\n"),
            std::string::npos);
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace marla
