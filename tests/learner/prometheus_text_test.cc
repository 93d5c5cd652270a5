// The Prometheus text format writer and the run's metric families (process/prometheus_text.h,
// learner/run_metrics.h). Real scrapers reading the file: tests/prometheus/prometheus_test.sh.
#include "process/prometheus_text.h"

#include <gtest/gtest.h>
#include <unistd.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <limits>
#include <regex>
#include <sstream>
#include <stdexcept>

#include "learner/run_metrics.h"

namespace marla {
namespace {

namespace fs = std::filesystem;

std::string ReadAll(const fs::path& path) {
  std::ifstream in(path);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

// Every line of `text` is a HELP, a TYPE or a sample line of the text format, and every
// sample's family was introduced by HELP and TYPE lines just before its samples.
void ExpectWellFormed(const std::string& text) {
  static const std::regex help(R"(# HELP ([a-zA-Z_:][a-zA-Z0-9_:]*) .*)");
  static const std::regex type(R"(# TYPE ([a-zA-Z_:][a-zA-Z0-9_:]*) (counter|gauge))");
  static const std::regex sample(
      R"(([a-zA-Z_:][a-zA-Z0-9_:]*)(\{[a-zA-Z_][a-zA-Z0-9_]*="([^"\\\n]|\\[\\"n])*"(,[a-zA-Z_][a-zA-Z0-9_]*="([^"\\\n]|\\[\\"n])*")*\})? (NaN|[+-]Inf|-?[0-9]+(\.[0-9]+)?(e[+-][0-9]+)?))");
  ASSERT_FALSE(text.empty());
  ASSERT_EQ(text.back(), '\n');
  std::istringstream in(text);
  std::string line, family;
  std::smatch m;
  while (std::getline(in, line)) {
    if (std::regex_match(line, m, help)) {
      family = m[1];
    } else if (std::regex_match(line, m, type)) {
      EXPECT_EQ(m[1], family) << line;
    } else {
      ASSERT_TRUE(std::regex_match(line, m, sample)) << "not a sample line: " << line;
      EXPECT_EQ(m[1], family) << line;
    }
  }
}

TEST(PrometheusTextTest, NamesFollowTheAllowedAlphabets) {
  EXPECT_TRUE(IsValidPromMetricName("marla_agent_steps_total"));
  EXPECT_TRUE(IsValidPromMetricName("job:rate5m"));
  EXPECT_TRUE(IsValidPromMetricName("_x9"));
  EXPECT_FALSE(IsValidPromMetricName(""));
  EXPECT_FALSE(IsValidPromMetricName("9lives"));
  EXPECT_FALSE(IsValidPromMetricName("agent-steps"));
  EXPECT_FALSE(IsValidPromMetricName("bayes risk"));
  EXPECT_TRUE(IsValidPromLabelName("reason"));
  EXPECT_TRUE(IsValidPromLabelName("_x"));
  EXPECT_FALSE(IsValidPromLabelName("__name__"));  // reserved for Prometheus
  EXPECT_FALSE(IsValidPromLabelName("a:b"));
  EXPECT_FALSE(IsValidPromLabelName("1a"));
  EXPECT_FALSE(IsValidPromLabelName(""));
}

TEST(PrometheusTextTest, LabelValuesAndHelpAreEscapedAsTheFormatSays) {
  EXPECT_EQ(EscapePromLabelValue(R"(a\b"c)"
                                 "\nd"),
            R"(a\\b\"c\nd)");
  EXPECT_EQ(EscapePromLabelValue("plain run-1 ü"), "plain run-1 ü");
  EXPECT_EQ(EscapePromHelp("say \"hi\"\\\nbye"), R"(say "hi"\\\nbye)");
}

TEST(PrometheusTextTest, ValuesAreIntegersWhereExactElseShortestRoundTrip) {
  EXPECT_EQ(FormatPromValue(0), "0");
  EXPECT_EQ(FormatPromValue(1500000), "1500000");
  EXPECT_EQ(FormatPromValue(-3), "-3");
  EXPECT_EQ(FormatPromValue(9007199254740992.0), "9007199254740992");
  EXPECT_EQ(FormatPromValue(0.25), "0.25");
  EXPECT_EQ(std::stod(FormatPromValue(0.1)), 0.1);
  EXPECT_EQ(std::stod(FormatPromValue(1.0 / 3)), 1.0 / 3);
  EXPECT_EQ(std::stod(FormatPromValue(1e300)), 1e300);
  EXPECT_EQ(FormatPromValue(std::nan("")), "NaN");
  EXPECT_EQ(FormatPromValue(std::numeric_limits<double>::infinity()), "+Inf");
  EXPECT_EQ(FormatPromValue(-std::numeric_limits<double>::infinity()), "-Inf");
}

TEST(PrometheusTextTest, RendersHelpTypeAndSamplesWithTheCommonLabelsFirst) {
  const std::vector<PromFamily> families = {
      {"marla_agent_steps_total", "Agent-steps trained on", PromFamily::kCounter, {{{}, 1200}}},
      {"marla_rejected_messages_total",
       "Refused, by reason",
       PromFamily::kCounter,
       {{{{"reason", "parse"}}, 2}, {{{"reason", "dup\"licate"}}, 1}}},
      {"marla_unused", "Never measured", PromFamily::kGauge, {}},
      {"marla_bayes_risk_moving_average", "Risk", PromFamily::kGauge, {{{}, 0.125}}},
  };
  const std::string text = RenderPromText(families, {{"run", "m3 \"a\""}});
  EXPECT_EQ(text,
            "# HELP marla_agent_steps_total Agent-steps trained on\n"
            "# TYPE marla_agent_steps_total counter\n"
            "marla_agent_steps_total{run=\"m3 \\\"a\\\"\"} 1200\n"
            "# HELP marla_rejected_messages_total Refused, by reason\n"
            "# TYPE marla_rejected_messages_total counter\n"
            "marla_rejected_messages_total{run=\"m3 \\\"a\\\"\",reason=\"parse\"} 2\n"
            "marla_rejected_messages_total{run=\"m3 \\\"a\\\"\",reason=\"dup\\\"licate\"} 1\n"
            "# HELP marla_bayes_risk_moving_average Risk\n"
            "# TYPE marla_bayes_risk_moving_average gauge\n"
            "marla_bayes_risk_moving_average{run=\"m3 \\\"a\\\"\"} 0.125\n");
  ExpectWellFormed(text);
  EXPECT_EQ(RenderPromText({{"up", "x", PromFamily::kGauge, {{{}, 1}}}}), "# HELP up x\n# TYPE up gauge\nup 1\n");
}

TEST(PrometheusTextTest, RefusesWhatWouldMakeAScraperDropTheFile) {
  auto gauge = [](std::string name, PromLabels labels = {}) {
    return PromFamily{std::move(name), "h", PromFamily::kGauge, {{std::move(labels), 1}}};
  };
  EXPECT_THROW(RenderPromText({gauge("bad-name")}), std::invalid_argument);
  EXPECT_THROW(RenderPromText({gauge("a"), gauge("a")}), std::invalid_argument);
  EXPECT_THROW(RenderPromText({gauge("a", {{"__x", "1"}})}), std::invalid_argument);
  EXPECT_THROW(RenderPromText({gauge("a", {{"run", "1"}})}, {{"run", "r"}}), std::invalid_argument);
  EXPECT_THROW(RenderPromText({{"a_steps", "h", PromFamily::kCounter, {{{}, 1}}}}), std::invalid_argument);
  EXPECT_THROW(RenderPromText({{"a_total", "h", PromFamily::kCounter, {{{}, -1}}}}), std::invalid_argument);
  EXPECT_THROW(RenderPromText({{"a_total", "h", PromFamily::kCounter, {{{}, std::nan("")}}}}), std::invalid_argument);
  // The same label set twice, in another order, is one series given twice.
  EXPECT_THROW(
      RenderPromText({{"a", "h", PromFamily::kGauge, {{{{"x", "1"}, {"y", "2"}}, 1}, {{{"y", "2"}, {"x", "1"}}, 2}}}}),
      std::invalid_argument);
  EXPECT_NO_THROW(RenderPromText({{"a", "h", PromFamily::kGauge, {{{{"x", "1"}}, 1}, {{{"x", "2"}}, 2}}}}));
}

TEST(RunMetricsTest, TheRunLabelIsTheRunDirectorysName) {
  EXPECT_EQ(RunLabel("runs/m3-20250101-120000"), "m3-20250101-120000");
  EXPECT_EQ(RunLabel("runs/m3-20250101-120000/"), "m3-20250101-120000");
  EXPECT_EQ(RunLabel("/tmp/r"), "r");
  EXPECT_EQ(RunLabel("r"), "r");
}

bool Has(const std::vector<PromFamily>& families, const std::string& name) {
  for (const auto& f : families) {
    if (f.name == name && !f.samples.empty()) return true;
  }
  return false;
}

TEST(RunMetricsTest, FamiliesWithoutAValueYetAreLeftOutAndLearnerCountersOnlyWithIngest) {
  RunMetricsSnapshot snapshot;
  snapshot.driver = "trainer";
  snapshot.progress.total_steps = 5000;
  auto families = RunMetricFamilies(snapshot);
  EXPECT_TRUE(Has(families, "marla_agent_steps_total"));
  EXPECT_TRUE(Has(families, "marla_updates_total"));
  EXPECT_FALSE(Has(families, "marla_bayes_risk_moving_average"));  // no update yet
  EXPECT_FALSE(Has(families, "marla_ppo_kl"));
  EXPECT_FALSE(Has(families, "marla_validation_bayes_risk"));  // validation off
  EXPECT_FALSE(Has(families, "marla_workers_connected"));      // in-process: no workers
  ExpectWellFormed(RenderPromText(families, {{"run", "r"}}));

  MetricsRow row;
  row.update = 1;
  row.bayes_risk = 0.5;
  row.stats.kl = 0.01;
  row.policy_lag_max = 2;
  IngestCounters counters;
  counters.rejected["parse"] = 3;
  counters.rejected["duplicate"] = 1;
  counters.accepted_batches = 7;
  snapshot.driver = "learner";
  snapshot.last_update = row;
  snapshot.progress.updates = 1;
  snapshot.progress.bayes_risk_avg = 0.5;
  snapshot.progress.validation_risk = 0.4;
  snapshot.progress.workers = 2;
  snapshot.ingest = &counters;
  snapshot.received_bytes = 123456;
  families = RunMetricFamilies(snapshot);
  for (const char* name : {"marla_bayes_risk_moving_average", "marla_ppo_kl", "marla_policy_lag_max",
                           "marla_validation_bayes_risk", "marla_workers_connected", "marla_received_bytes_total",
                           "marla_checkpoint_failures_total", "marla_rejected_messages_total"}) {
    EXPECT_TRUE(Has(families, name)) << name;
  }
  EXPECT_FALSE(Has(families, "marla_best_validation_bayes_risk"));  // NaN: not known
  const std::string text = RenderPromText(families, {{"run", "r"}});
  ExpectWellFormed(text);
  EXPECT_NE(text.find("marla_rejected_messages_total{run=\"r\",reason=\"parse\"} 3\n"), std::string::npos) << text;
  EXPECT_NE(text.find("marla_rejected_messages_total{run=\"r\",reason=\"duplicate\"} 1\n"), std::string::npos);
  EXPECT_NE(text.find("marla_workers_connected{run=\"r\"} 2\n"), std::string::npos);
  EXPECT_NE(text.find("marla_received_bytes_total{run=\"r\"} 123456\n"), std::string::npos);
  EXPECT_NE(text.find("marla_run_info{run=\"r\",driver=\"learner\"} 1\n"), std::string::npos);
}

class RunMetricsFileTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() / ("marla-prom-test-" + std::to_string(::getpid()));
    fs::remove_all(dir_);
    fs::create_directories(dir_ / "run \"one\"");
  }
  void TearDown() override { fs::remove_all(dir_); }
  fs::path dir_;
};

TEST_F(RunMetricsFileTest, WritesTheFileAtomicallyAtMostEveryInterval) {
  const fs::path run = dir_ / "run \"one\"";
  RunMetricsFile file(run.string());
  EXPECT_EQ(file.path(), (run / "metrics.prom").string());
  EXPECT_TRUE(file.Due());
  RunMetricsSnapshot snapshot;
  snapshot.driver = "trainer";
  snapshot.progress.agent_steps = 640;
  snapshot.finished = true;
  file.Write(snapshot);
  const auto now = RunMetricsFile::Clock::now();
  EXPECT_FALSE(file.Due(now));
  EXPECT_TRUE(file.Due(now + RunMetricsFile::kInterval));
  const std::string text = ReadAll(run / "metrics.prom");
  ExpectWellFormed(text);
  EXPECT_NE(text.find("marla_agent_steps_total{run=\"run \\\"one\\\"\"} 640\n"), std::string::npos) << text;
  EXPECT_NE(text.find("marla_run_finished{run=\"run \\\"one\\\"\"} 1\n"), std::string::npos) << text;
  EXPECT_EQ(file.write_failures(), 0u);
  for (const auto& entry : fs::directory_iterator(run)) {  // no temp file left behind
    EXPECT_EQ(entry.path().filename(), "metrics.prom");
  }
}

TEST_F(RunMetricsFileTest, AFailedWriteIsCountedNotThrownAndReportedOnceItSucceeds) {
  const fs::path run = dir_ / "gone";
  RunMetricsFile file(run.string());
  RunMetricsSnapshot snapshot;
  snapshot.driver = "trainer";
  EXPECT_NO_THROW(file.Write(snapshot));  // the directory does not exist
  EXPECT_NO_THROW(file.Write(snapshot));
  EXPECT_EQ(file.write_failures(), 2u);
  fs::create_directories(run);
  file.Write(snapshot);
  EXPECT_NE(ReadAll(run / "metrics.prom").find("marla_metrics_prom_write_failures_total{run=\"gone\"} 2\n"),
            std::string::npos);
}

}  // namespace
}  // namespace marla
