#include "cli/local_cluster.h"

#include <signal.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <deque>
#include <filesystem>
#include <fstream>
#include <thread>
#include <vector>

#include "process/subprocess.h"

namespace marla {
namespace fs = std::filesystem;

namespace {

using Clock = std::chrono::steady_clock;
// A worker that crashes this often is given up on (a crash loop, not bad luck); one that crashes
// now and then over a long run is restarted every time.
constexpr int kMaxRestartsPerWindow = 10;
constexpr auto kRestartWindow = std::chrono::seconds(60);

std::string ReadEndpoint(const fs::path& file) {
  std::ifstream in(file);
  std::string endpoint;
  std::getline(in, endpoint);
  return endpoint;
}

}  // namespace

std::string ExecutableDirectory() {
  std::error_code ec;
  const fs::path self = fs::read_symlink("/proc/self/exe", ec);
  return ec ? std::string(".") : self.parent_path().string();
}

namespace {

// Where the learner ranks of a run meet: a FileStore, fresh for each start.
std::string RankStore(const ClusterOptions& o) { return (fs::path(o.run_dir) / "ranks.store").string(); }

std::vector<std::string> RankArgv(const ClusterOptions& o, int rank) {
  return {"--ranks",      std::to_string(o.learner_ranks), "--rank", std::to_string(rank),
          "--rendezvous", "file:" + RankStore(o)};
}

std::vector<std::string> LearnerArgv(const fs::path& bin, const ClusterOptions& o) {
  std::vector<std::string> argv = {(bin / "marla-learner").string(), "--bind", "tcp://127.0.0.1:0", "--run-dir",
                                   o.run_dir};
  if (o.resume) {
    argv.insert(argv.end(), {"--resume", o.run_dir});
  } else {
    argv.insert(argv.end(), {"--config", o.config_path});
  }
  if (o.steps) argv.insert(argv.end(), {"--steps", std::to_string(*o.steps)});
  if (o.learner_ranks > 1) {
    const auto rank_argv = RankArgv(o, 0);
    argv.insert(argv.end(), rank_argv.begin(), rank_argv.end());
  }
  return argv;
}

// The learner binds a free port and writes it to <run_dir>/endpoint, after its warm start: an
// imitation of the teacher takes tens of seconds, and minutes on loaded cores, so the wait
// has no deadline while the learner runs. A stop request ends it. "" (and *report filled) when
// the learner exited or a stop came first.
std::string WaitForEndpoint(ChildProcess& learner, const fs::path& endpoint_file, const ClusterOptions& o,
                            ClusterReport* report) {
  std::error_code ec;
  std::string endpoint;
  const auto patience_note = Clock::now() + std::chrono::seconds(60);
  bool noted = false;
  while (endpoint.empty()) {
    if (!learner.running()) {
      report->exit_code = 1;
      report->message = "marla-learner exited before listening (" + DescribeWaitStatus(*learner.status()) + ")";
      return "";
    }
    if (o.stop && o.stop->load()) {
      learner.Stop(std::chrono::seconds(5));
      report->stopped_early = true;
      report->message = "stopped before marla-learner started listening";
      return "";
    }
    if (!noted && Clock::now() > patience_note) {
      std::fprintf(stderr,
                   "marla: marla-learner (pid %d) has not started listening after 60 s (a warm start "
                   "imitates its teacher first); still waiting\n",
                   learner.pid());
      noted = true;
    }
    if (fs::exists(endpoint_file, ec)) endpoint = ReadEndpoint(endpoint_file);
    if (endpoint.empty()) std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  return endpoint;
}

// The worker processes of the run, each restarted when it crashes unless it crashes too often.
class WorkerPool {
 public:
  WorkerPool(const fs::path& bin, const fs::path& run_dir, const ClusterOptions& o, std::string endpoint)
      : bin_(bin), envs_per_worker_(o.envs_per_worker), endpoint_(std::move(endpoint)) {
    workers_.resize(static_cast<size_t>(o.workers));
    for (int i = 0; i < o.workers; ++i) {
      Worker& w = workers_[static_cast<size_t>(i)];
      w.name = "worker-" + std::to_string(i);
      w.log = (run_dir / "logs" / (w.name + ".log")).string();
    }
  }

  void StartAll() {
    for (auto& w : workers_) Start(w);
  }

  // Restarts the workers that crashed since the last call (at most kMaxRestartsPerWindow per
  // worker within kRestartWindow); one that exited cleanly was told to stop by the learner.
  void RestartCrashed(ClusterReport* report) {
    for (auto& w : workers_) {
      if (w.process.running() || w.done) continue;
      const int status = *w.process.status();
      if (ExitedCleanly(status)) {  // told to stop by the learner: the run is ending
        w.done = true;
        continue;
      }
      std::fprintf(stderr, "\nmarla train: %s (pid %d) ended with %s; log %s\n", w.name.c_str(), w.process.pid(),
                   DescribeWaitStatus(status).c_str(), w.log.c_str());
      if (w.given_up) continue;
      while (!w.restarts.empty() && Clock::now() - w.restarts.front() > kRestartWindow) w.restarts.pop_front();
      if (static_cast<int>(w.restarts.size()) >= kMaxRestartsPerWindow) {
        std::fprintf(stderr, "marla train: %s crashed %d times within %lld s: not restarting it\n", w.name.c_str(),
                     kMaxRestartsPerWindow, static_cast<long long>(kRestartWindow.count()));
        w.given_up = true;
        continue;
      }
      w.restarts.push_back(Clock::now());
      ++report->worker_restarts;
      try {
        Start(w);
      } catch (const std::exception& e) {
        std::fprintf(stderr, "marla train: cannot restart %s: %s\n", w.name.c_str(), e.what());
        w.given_up = true;
      }
    }
  }

  bool AllGivenUp() const {
    return std::all_of(workers_.begin(), workers_.end(), [](const Worker& w) { return w.given_up; });
  }

  // The learner told the workers to stop; give them a moment, then make sure.
  void StopAll() {
    for (auto& w : workers_) {
      if (!w.process.WaitFor(std::chrono::seconds(5))) w.process.Stop(std::chrono::seconds(2));
    }
  }

 private:
  struct Worker {
    ChildProcess process;
    std::string name, log;
    std::deque<Clock::time_point> restarts;  // within the last kRestartWindow
    bool done = false, given_up = false;
  };

  void Start(Worker& w) {
    std::vector<std::string> argv = {(bin_ / "marla-worker").string(), "--learner", endpoint_, "--id", w.name};
    if (envs_per_worker_ > 0) argv.insert(argv.end(), {"--envs", std::to_string(envs_per_worker_)});
    w.process = ChildProcess::Spawn(argv, w.log);
  }

  fs::path bin_;
  int envs_per_worker_;
  std::string endpoint_;
  std::vector<Worker> workers_;
};

// Runs until the learner exits: forwards a stop request to it (and kills it 60 s later), keeps
// the workers going, and stops the learner cleanly once every worker was given up on. Returns
// whether that happened.
bool SuperviseUntilLearnerEnds(ChildProcess& learner, WorkerPool& workers, const ClusterOptions& o,
                               ClusterReport* report) {
  bool forwarded_stop = false, all_workers_lost = false;
  Clock::time_point stop_time;
  while (learner.running()) {
    if (o.stop && o.stop->load() && !forwarded_stop) {
      learner.Signal(SIGTERM);
      forwarded_stop = true;
      stop_time = Clock::now();
      report->stopped_early = true;
    }
    if (forwarded_stop && Clock::now() - stop_time > std::chrono::seconds(60)) {
      std::fprintf(stderr, "marla train: the learner did not stop within 60 s; killing it\n");
      learner.Stop(std::chrono::milliseconds(0));
      break;
    }
    if (!forwarded_stop) workers.RestartCrashed(report);
    // With every worker given up on, nothing would ever train again: stop the learner cleanly.
    if (!forwarded_stop && workers.AllGivenUp()) {
      std::fprintf(stderr, "marla train: no worker left; stopping the learner (final checkpoint kept)\n");
      learner.Signal(SIGTERM);
      forwarded_stop = true;
      stop_time = Clock::now();
      report->stopped_early = true;
      all_workers_lost = true;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  return all_workers_lost;
}

}  // namespace

ClusterReport RunLocalCluster(const ClusterOptions& o) {
  ClusterReport report;
  const fs::path bin = ExecutableDirectory();
  const fs::path run_dir(o.run_dir);
  std::error_code ec;
  fs::create_directories(run_dir / "logs", ec);
  if (ec) {
    report.exit_code = 2;
    report.message = "cannot create " + (run_dir / "logs").string() + ": " + ec.message();
    return report;
  }
  const fs::path endpoint_file = run_dir / "endpoint";
  fs::remove(endpoint_file, ec);  // a stale one from an earlier learner must not be used

  fs::remove(RankStore(o), ec);
  std::vector<ChildProcess> ranks;  // ranks 1 .. R-1: they end when rank 0 does
  ChildProcess learner;
  try {
    for (int r = 1; r < o.learner_ranks; ++r) {
      std::vector<std::string> argv = {(bin / "marla-learner").string()};
      const auto rank_argv = RankArgv(o, r);
      argv.insert(argv.end(), rank_argv.begin(), rank_argv.end());
      ranks.push_back(
          ChildProcess::Spawn(argv, (run_dir / "logs" / ("learner-rank-" + std::to_string(r) + ".log")).string()));
    }
    learner = ChildProcess::Spawn(LearnerArgv(bin, o), o.learner_output);
  } catch (const std::exception& e) {
    report.exit_code = 2;
    report.message = e.what();
    return report;
  }
  const std::string endpoint = WaitForEndpoint(learner, endpoint_file, o, &report);
  if (endpoint.empty()) return report;

  WorkerPool workers(bin, run_dir, o, endpoint);
  workers.StartAll();
  const bool all_workers_lost = SuperviseUntilLearnerEnds(learner, workers, o, &report);
  workers.StopAll();
  for (auto& rank : ranks) {
    if (!rank.WaitFor(std::chrono::seconds(10))) rank.Stop(std::chrono::seconds(2));
  }
  fs::remove(RankStore(o), ec);
  const int status = learner.status().value_or(-1);
  if (all_workers_lost) {
    report.exit_code = 1;
    report.message = "every worker crashed repeatedly (see the worker logs); resume with --resume once fixed";
  } else if (!learner.status() || !ExitedCleanly(status)) {
    report.exit_code = 1;
    report.message = "marla-learner ended with " + (learner.status() ? DescribeWaitStatus(status) : "no status");
  }
  return report;
}

}  // namespace marla
