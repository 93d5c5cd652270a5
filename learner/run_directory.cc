#include "learner/run_directory.h"

#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <ctime>
#include <filesystem>
#include <stdexcept>
#include <vector>

#include "env/config.h"
#include "learner/training_driver.h"
#include "process/checkpoint_file.h"

namespace marla {
namespace fs = std::filesystem;

namespace {

constexpr char kMetricsHeader[] =
    "update,agent_steps,episodes,wall_seconds,bayes_risk,error_rate,avg_samples,policy_loss,value_loss,kl,kl_coeff,"
    "entropy,lr,explained_variance,clip_fraction,policy_lag,policy_lag_max,workers\n";
constexpr char kValidationHeader[] =
    "update,agent_steps,wall_seconds,bayes_risk,bayes_risk_ci95,error_rate,avg_samples,best\n";

}  // namespace

std::string DefaultRunDir(const ExperimentConfig& config) {
  char stamp[32];
  const std::time_t now = std::time(nullptr);
  std::strftime(stamp, sizeof stamp, "%Y%m%d-%H%M%S", std::localtime(&now));
  return "runs/" + (config.name().empty() ? std::string("run") : config.name()) + "-" + stamp;
}

RunConfig LoadRunConfig(const std::string& config_path, const std::string& resume_dir, const std::string& run_dir) {
  RunConfig out;
  if (!resume_dir.empty()) {
    out.config = ReadLatestCheckpoint(resume_dir).config();
    out.run_dir = resume_dir;
    out.resume = true;
    return out;
  }
  if (config_path.empty()) throw std::invalid_argument("give --config FILE or --resume DIR (see --help)");
  out.config = LoadExperimentConfig(config_path);
  ValidateTrainingConfig(out.config, config_path);  // errors name the file, before a run starts
  out.run_dir = run_dir.empty() ? DefaultRunDir(out.config) : run_dir;
  return out;
}

namespace {

// Opens a per-update CSV for appending. A new run (or a missing file) starts it with `header`;
// a resumed run keeps only the rows of updates up to `resumed_updates` (later ones were
// written before a crash and are trained again).
std::ofstream OpenUpdateCsv(const fs::path& path, const char* header, bool resume, uint64_t resumed_updates) {
  std::error_code ec;
  const bool fresh = !resume || !fs::exists(path, ec);
  if (!fresh) {
    std::ifstream in(path);
    std::string line, kept;
    bool first = true;
    while (std::getline(in, line)) {
      if (first || std::strtoull(line.c_str(), nullptr, 10) <= resumed_updates) kept += line + "\n";
      first = false;
    }
    WriteFileAtomically(path.string(), kept);
  }
  std::ofstream out(path, fresh ? std::ios::trunc : std::ios::app);
  if (!out) throw CheckpointError("cannot write " + path.string());
  if (fresh) out << header << std::flush;
  return out;
}

// A failed write (a full disk) loses this row; clear the error so later rows are written once
// there is space again.
void FlushRow(std::ofstream& out, uint64_t& failures) {
  out.flush();
  if (!out) {
    out.clear();
    ++failures;
  }
}

}  // namespace

RunDirectory::RunDirectory(const std::string& dir, bool resume, const ExperimentConfig& config,
                           uint64_t resumed_updates)
    : dir_(dir), resume_(resume), resumed_updates_(resumed_updates) {
  std::error_code ec;
  fs::create_directories(fs::path(dir) / "checkpoints", ec);
  if (ec) throw CheckpointError("cannot create run directory " + dir + ": " + ec.message());
  if (!resume) WriteFileAtomically((fs::path(dir) / "config.textproto").string(), ConfigToText(config));
  metrics_ = OpenUpdateCsv(fs::path(dir) / "metrics.csv", kMetricsHeader, resume, resumed_updates);
}

void RunDirectory::AppendMetrics(const MetricsRow& r) {
  const UpdateStats& s = r.stats;
  metrics_ << r.update << ',' << r.agent_steps << ',' << r.episodes << ',' << r.wall_seconds << ',' << r.bayes_risk
           << ',' << r.error_rate << ',' << r.avg_samples << ',' << s.policy_loss << ',' << s.value_loss << ',' << s.kl
           << ',' << s.kl_coeff << ',' << s.entropy << ',' << s.lr << ',' << s.explained_variance << ','
           << s.clip_fraction << ',' << r.policy_lag_mean << ',' << r.policy_lag_max << ',' << r.workers << '\n';
  FlushRow(metrics_, metrics_write_failures_);
}

void RunDirectory::AppendValidation(const ValidationRow& r) {
  if (!validation_.is_open()) {
    validation_ = OpenUpdateCsv(fs::path(dir_) / "validation.csv", kValidationHeader, resume_, resumed_updates_);
  }
  validation_ << r.update << ',' << r.agent_steps << ',' << r.wall_seconds << ',' << r.bayes_risk << ','
              << r.bayes_risk_ci95 << ',' << r.error_rate << ',' << r.avg_samples << ',' << (r.best ? 1 : 0) << '\n';
  FlushRow(validation_, metrics_write_failures_);
}

void RunDirectory::SavePeriodic(const Checkpoint& checkpoint, int keep) {
  char name[64];
  std::snprintf(name, sizeof name, "ckpt-%08llu.ckpt", static_cast<unsigned long long>(checkpoint.updates()));
  const fs::path dir = fs::path(dir_) / "checkpoints";
  WriteCheckpoint((dir / name).string(), checkpoint);
  const std::vector<std::string> files = PeriodicCheckpointFiles(dir_);
  std::error_code ec;
  for (size_t i = 0; i + keep < files.size(); ++i) fs::remove(files[i], ec);
}

std::string RunDirectory::best_path() const { return (fs::path(dir_) / "best.ckpt").string(); }

void RunDirectory::SaveBest(const Checkpoint& checkpoint) { WriteCheckpoint(best_path(), checkpoint); }

std::string RunDirectory::SaveFinal(const Checkpoint& checkpoint) {
  const std::string path = (fs::path(dir_) / "final.ckpt").string();
  WriteCheckpoint(path, checkpoint);
  return path;
}

}  // namespace marla
