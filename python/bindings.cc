// _marla: the compiled part of the Python package `marla` (python/marla/__init__.py wraps it).
//
// Everything goes through the same C++ the CLI runs (MakeEnvSpec, VecEnv, MakePolicy, Evaluate,
// EvalSummaryToJson), so a seed gives the same episodes and the same numbers as `marla eval`.
// VecEnv writes its observations, global states and legal masks straight into numpy arrays the
// env owns: step() returns those arrays themselves (no copy), and the next step overwrites them.
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstring>
#include <functional>
#include <limits>
#include <map>
#include <memory>
#include <optional>
#include <stdexcept>
#include <string>
#include <type_traits>
#include <vector>

#include "comparison/eval_report.h"
#include "comparison/make_policy.h"
#include "env/config.h"
#include "env/env_spec.h"
#include "env/vec_env.h"
#include "evaluation/eval_stats.h"
#include "evaluation/policy.h"
#include "policies/observation_model.h"

namespace py = pybind11;

namespace marla {
namespace {

// A validated experiment config: the env section as an EnvSpec, ppo and runtime sections with
// their defaults filled in, as `marla train` validates them.
struct ConfigHandle {
  ExperimentConfig config;
  EnvSpec spec;
  std::string source;
  std::string env_bytes;  // the env section serialized: two configs with equal bytes are one env
};
using ConfigPtr = std::shared_ptr<ConfigHandle>;

ConfigPtr MakeConfig(ExperimentConfig config, const std::string& source) {
  auto c = std::make_shared<ConfigHandle>();
  c->spec = MakeEnvSpec(config.env(), source);
  *config.mutable_ppo() = ValidatedPpoConfig(config.ppo(), source);
  *config.mutable_runtime() = ValidatedRuntimeConfig(config.runtime(), source);
  c->config = std::move(config);
  c->source = source;
  c->config.env().SerializeToString(&c->env_bytes);
  return c;
}

ConfigPtr LoadConfigText(const std::string& text, const std::string& source) {
  return MakeConfig(ParseExperimentConfig(text, source), source);
}

ConfigPtr LoadConfigFile(const std::string& path) { return MakeConfig(LoadExperimentConfig(path), path); }

// `marla eval --sampling-cost`: the same config with env.sampling_cost replaced, re-validated.
ConfigPtr WithSamplingCost(const ConfigHandle& c, double cost) {
  ExperimentConfig config = c.config;
  config.mutable_env()->set_sampling_cost(cost);
  return MakeConfig(std::move(config), c.source);
}

// A policy of the Python API: its spec string and a factory for one C++ instance per VecEnv
// (a TeamPolicy keeps per-slot memory such as fusion's beliefs, so it must follow one env).
struct PolicyHandle {
  std::string name;
  ConfigPtr config;
  std::function<std::unique_ptr<TeamPolicy>(const EnvSpec&)> make;
  uint64_t serial;
  bool decentralized;
};
uint64_t next_serial = 1;
// collections.namedtuple StepResult, made at import.
py::object* step_result_type = nullptr;

std::shared_ptr<PolicyHandle> MakePolicyHandle(const std::string& spec_string, ConfigPtr config, uint64_t seed,
                                               bool greedy, bool refit, bool other_scenario) {
  const CheckpointPlay play{refit, other_scenario};
  // Made once here so a bad spec or checkpoint raises now, not at the first act().
  auto first = std::make_shared<std::unique_ptr<TeamPolicy>>(MakePolicy(spec_string, config->spec, seed, greedy, play));
  auto p = std::make_shared<PolicyHandle>();
  p->name = (*first)->name();
  p->decentralized = (*first)->decentralized();
  p->config = config;
  p->serial = next_serial++;
  p->make = [first, spec_string, seed, greedy, play](const EnvSpec& spec) {
    if (*first) return std::move(*first);  // the instance made above serves the first env
    return MakePolicy(spec_string, spec, seed, greedy, play);
  };
  return p;
}

void CheckSameEnv(const ConfigHandle& a, const ConfigHandle& b, const std::string& what) {
  if (a.env_bytes != b.env_bytes) {
    throw std::invalid_argument(what + " was made for the env of " + a.source + " (" + a.spec.Describe() +
                                "), not for the env of " + b.source + " (" + b.spec.Describe() + ")");
  }
}

py::array BoolView(py::array_t<uint8_t>& bytes) { return bytes.attr("view")(py::dtype("bool")); }

// An integer array of any dtype as int32, refusing (ValueError, naming `what`, the index and the
// value) any value int32 cannot hold, where a cast would wrap it onto another action.
template <typename Wide>
py::array_t<int32_t> NarrowToInt32(const py::array& arr, const std::string& what) {
  auto wide = py::array_t<Wide, py::array::c_style | py::array::forcecast>::ensure(arr);
  py::array_t<int32_t> out(wide.size());
  const Wide* in = wide.data();
  int32_t* narrow = out.mutable_data();
  for (py::ssize_t i = 0; i < wide.size(); ++i) {
    const Wide v = in[i];
    if (v > static_cast<Wide>(std::numeric_limits<int32_t>::max()) ||
        (std::is_signed_v<Wide> && v < static_cast<Wide>(std::numeric_limits<int32_t>::min()))) {
      throw std::invalid_argument(what + "[" + std::to_string(i) + "] = " + std::to_string(v) +
                                  ": outside int32, so no action or declaration");
    }
    narrow[i] = static_cast<int32_t>(v);
  }
  return out;
}

py::array_t<int32_t> CheckedInt32(const py::array& arr, const std::string& what) {
  if (arr.dtype().kind() == 'u' && arr.itemsize() == 8) return NarrowToInt32<uint64_t>(arr, what);
  return NarrowToInt32<int64_t>(arr, what);  // every other integer dtype fits int64
}

// Held while a VecEnv steps, acts or resets: a second thread that tries the same env meanwhile
// gets RuntimeError instead of a race on its buffers (each thread should step an env of its own).
class StepGuard {
 public:
  explicit StepGuard(std::atomic<bool>& busy) : busy_(busy) {
    if (busy_.exchange(true)) {
      throw std::runtime_error("VecEnv: already stepping in another thread; give each thread a VecEnv of its own");
    }
  }
  ~StepGuard() { busy_.store(false); }
  StepGuard(const StepGuard&) = delete;
  StepGuard& operator=(const StepGuard&) = delete;

 private:
  std::atomic<bool>& busy_;
};

// Episode indices stay exact as float64 (numpy, JSON) and far from int64's overflow.
constexpr int64_t kMaxFirstEpisode = int64_t{1} << 53;

// Where each field of a finished-episode record lies (bytes, packed): the numpy dtype and the
// copy into it both read this.
struct FinishedLayout {
  explicit FinishedLayout(int k)
      : samples(40), declaration(40 + 4 * k), confidence(40 + 8 * k), size(40 + 16 * static_cast<size_t>(k)) {}
  size_t episode = 0, anomaly = 8, wrong = 12, horizon_stopped = 16, total_samples = 20, terminal_cost = 24,
         bayes_risk = 32;
  size_t samples, declaration, confidence;  // K values each
  size_t size;
};

class VecEnvHandle {
 public:
  VecEnvHandle(ConfigPtr config, int num_envs, uint64_t seed, int64_t max_episodes, int64_t first_episode)
      : config_(std::move(config)), serial_(next_serial++) {
    if (num_envs < 1 || num_envs > (1 << 20)) {
      throw std::invalid_argument("num_envs = " + std::to_string(num_envs) + ": must be 1 to 1048576");
    }
    const EnvSpec& spec = config_->spec;
    const py::ssize_t e = num_envs, s = e * spec.num_agents;
    obs_ = py::array_t<float>({s, static_cast<py::ssize_t>(spec.observation_size())});
    state_ = py::array_t<float>({e, static_cast<py::ssize_t>(spec.global_state_size())});
    legal_bytes_ = py::array_t<uint8_t>({s, static_cast<py::ssize_t>(spec.num_actions())});
    active_bytes_ = py::array_t<uint8_t>(s);
    done_bytes_ = py::array_t<uint8_t>(e);
    live_bytes_ = py::array_t<uint8_t>(e);
    reward_ = py::array_t<double>(e);
    legal_ = BoolView(legal_bytes_);
    active_ = BoolView(active_bytes_);
    done_ = BoolView(done_bytes_);
    live_ = BoolView(live_bytes_);
    MakeFinishedDtype();
    result_type_ = *step_result_type;
    Reset(seed, max_episodes, first_episode, num_envs);
  }

  // reset(seed=None, first_episode=0): episodes first_episode, first_episode + 1, ... of `seed`
  // (default: the seed this env was made with) start afresh; policies' memories of this env end.
  py::object Reset(std::optional<uint64_t> seed, std::optional<int64_t> max_episodes, int64_t first_episode,
                   int num_envs = 0) {
    const StepGuard guard(stepping_);
    if (first_episode < 0 || first_episode > kMaxFirstEpisode) {
      throw std::invalid_argument("first_episode = " + std::to_string(first_episode) + ": must be 0 to 2**53");
    }
    if (seed) seed_ = *seed;
    if (max_episodes) max_episodes_ = *max_episodes;
    if (num_envs == 0) num_envs = env_->num_envs();
    if (first_episode == 0) {
      env_ = std::make_unique<VecEnv>(WithObservationModel(config_->spec), num_envs, seed_, max_episodes_);
    } else {
      // Slots start idle, then take episodes on from first_episode (as a resumed collector does).
      env_ = std::make_unique<VecEnv>(WithObservationModel(config_->spec), num_envs, seed_, /*max_episodes=*/0);
      env_->set_next_episode(first_episode);
      env_->set_max_episodes(max_episodes_);
      env_->FillIdleSlots();
    }
    policies_.clear();
    std::fill_n(reward_.mutable_data(), num_envs, 0.0);
    std::fill_n(done_bytes_.mutable_data(), num_envs, 0);
    Refresh();
    return Result(empty_finished_);
  }

  py::object Step(py::object actions, py::object declarations) {
    const size_t slots = static_cast<size_t>(env_->num_envs()) * env_->num_agents();
    auto a = IntArray(actions, "actions", slots);
    std::optional<py::array_t<int32_t>> d;
    if (!declarations.is_none()) d = IntArray(declarations, "declarations", slots);
    // The step and the arrays' refresh touch only C++ memory this env owns: other Python
    // threads run meanwhile. A second step of the same env at once is refused, not raced, until
    // the finished episodes are read back too.
    const StepGuard guard(stepping_);
    {
      py::gil_scoped_release release;
      if (d) {
        env_->Step(std::span<const int32_t>(a.data(), slots), std::span<const int32_t>(d->data(), slots));
      } else {
        env_->Step(std::span<const int32_t>(a.data(), slots));
      }
      double* reward = reward_.mutable_data();
      uint8_t* done = done_bytes_.mutable_data();
      for (int e = 0; e < env_->num_envs(); ++e) {
        reward[e] = env_->reward(e);
        done[e] = env_->done(e) ? 1 : 0;
      }
      Refresh();
    }
    return Result(Finished());
  }

  // Actions of a policy for the current state of this env, into arrays kept per (env, policy)
  // and reused on every call, as Evaluate reuses its buffers.
  py::tuple Act(PolicyHandle& policy) {
    auto it = policies_.find(policy.serial);
    if (it == policies_.end()) {
      CheckSameEnv(*policy.config, *config_, "policy '" + policy.name + "'");
      const py::ssize_t slots = static_cast<py::ssize_t>(env_->num_envs()) * env_->num_agents();
      Acting acting{policy.make(config_->spec), py::array_t<int32_t>(slots), py::array_t<int32_t>(slots)};
      std::fill_n(acting.actions.mutable_data(), slots, 0);
      std::fill_n(acting.declarations.mutable_data(), slots, kRuleDeclaration);
      it = policies_.emplace(policy.serial, std::move(acting)).first;
    }
    Acting& acting = it->second;
    const size_t slots = static_cast<size_t>(acting.actions.size());
    {
      // A C++ policy acts without the GIL (a Python callable takes it back for its call).
      const StepGuard guard(stepping_);
      py::gil_scoped_release release;
      acting.policy->Act(*env_, std::span<int32_t>(acting.actions.mutable_data(), slots),
                         std::span<int32_t>(acting.declarations.mutable_data(), slots));
    }
    return py::make_tuple(acting.actions, acting.declarations);
  }

  const ConfigPtr& config() const { return config_; }
  const VecEnv& env() const { return *env_; }
  VecEnv& env() { return *env_; }
  uint64_t seed() const { return seed_; }
  int64_t max_episodes() const { return max_episodes_; }
  void set_max_episodes(int64_t m) {
    max_episodes_ = m;
    env_->set_max_episodes(m);
  }
  void FillIdleSlots() {
    env_->FillIdleSlots();
    Refresh();
  }
  py::object observations() const { return obs_; }
  py::object states() const { return state_; }
  py::object legal() const { return legal_; }
  py::object active() const { return active_; }
  py::object live() const { return live_; }

  template <typename T, typename F>
  py::array_t<T> PerEnv(F f) const {
    py::array_t<T> out(env_->num_envs());
    for (int e = 0; e < env_->num_envs(); ++e) out.mutable_data()[e] = f(e);
    return out;
  }
  template <typename T, typename F>
  py::array_t<T> PerSlot(F f) const {
    py::array_t<T> out(static_cast<py::ssize_t>(env_->num_envs()) * env_->num_agents());
    for (py::ssize_t s = 0; s < out.size(); ++s) out.mutable_data()[s] = f(static_cast<int>(s));
    return out;
  }

 private:
  struct Acting {
    std::unique_ptr<TeamPolicy> policy;
    py::array_t<int32_t> actions, declarations;
  };

  // Integer arrays only: a float action would otherwise be truncated without a word.
  static py::array_t<int32_t> IntArray(const py::object& values, const char* what, size_t slots) {
    py::array arr = py::array::ensure(values);
    if (!arr) throw py::type_error(std::string(what) + ": expected an array of integers");
    const char kind = arr.dtype().kind();
    if (kind != 'i' && kind != 'u') {
      throw py::type_error(std::string(what) + ": expected integers, got dtype " +
                           py::str(arr.dtype()).cast<std::string>());
    }
    if (static_cast<size_t>(arr.size()) != slots) {
      throw std::invalid_argument(std::string(what) + ": " + std::to_string(arr.size()) +
                                  " values, need one per agent slot (num_envs * num_agents = " + std::to_string(slots) +
                                  ")");
    }
    return CheckedInt32(arr, what);
  }

  void Refresh() {
    const size_t slots = static_cast<size_t>(env_->num_envs()) * env_->num_agents();
    env_->WriteObservations(std::span<float>(obs_.mutable_data(), obs_.size()));
    env_->WriteGlobalStates(std::span<float>(state_.mutable_data(), state_.size()));
    env_->WriteLegalActions(std::span<uint8_t>(legal_bytes_.mutable_data(), legal_bytes_.size()));
    uint8_t* active = active_bytes_.mutable_data();
    for (size_t s = 0; s < slots; ++s) active[s] = env_->active(static_cast<int>(s)) ? 1 : 0;
    uint8_t* live = live_bytes_.mutable_data();
    for (int e = 0; e < env_->num_envs(); ++e) live[e] = env_->live(e) ? 1 : 0;
  }

  py::object Result(const py::object& finished) const {
    return result_type_(obs_, state_, legal_, active_, reward_, done_, finished);
  }

  // Finished episodes as a numpy structured array, one record per episode (packed layout).
  void MakeFinishedDtype() {
    const int k = config_->spec.num_agents;
    layout_ = FinishedLayout(k);
    const std::string kk = "(" + std::to_string(k) + ",)";
    py::list names, formats, offsets;
    auto add = [&](const char* name, const std::string& format, size_t offset) {
      names.append(name);
      formats.append(format);
      offsets.append(offset);
    };
    add("episode", "<i8", layout_.episode);
    add("anomaly", "<i4", layout_.anomaly);
    add("wrong", "<i4", layout_.wrong);
    add("horizon_stopped", "<i4", layout_.horizon_stopped);
    add("total_samples", "<i4", layout_.total_samples);
    add("terminal_cost", "<f8", layout_.terminal_cost);
    add("bayes_risk", "<f8", layout_.bayes_risk);
    add("samples", kk + "<i4", layout_.samples);
    add("declaration", kk + "<i4", layout_.declaration);
    add("confidence", kk + "<f8", layout_.confidence);
    py::dict d;
    d["names"] = names;
    d["formats"] = formats;
    d["offsets"] = offsets;
    d["itemsize"] = layout_.size;
    finished_dtype_ = py::dtype::from_args(d);
    empty_finished_ = py::array(finished_dtype_, std::vector<py::ssize_t>{0});
  }

  py::object Finished() const {
    const int n = env_->finished_count(), k = env_->num_agents();
    if (n == 0) return empty_finished_;
    py::array out(finished_dtype_, std::vector<py::ssize_t>{n});
    auto* base = static_cast<char*>(out.mutable_data());
    const FinishedLayout& at = layout_;
    for (int f = 0; f < n; ++f) {
      char* r = base + f * layout_.size;
      const VecEnv::Finished& fin = env_->finished(f);
      std::memcpy(r + at.episode, &fin.episode, 8);
      std::memcpy(r + at.anomaly, &fin.anomaly, 4);
      std::memcpy(r + at.wrong, &fin.wrong, 4);
      std::memcpy(r + at.horizon_stopped, &fin.horizon_stopped, 4);
      std::memcpy(r + at.total_samples, &fin.total_samples, 4);
      std::memcpy(r + at.terminal_cost, &fin.terminal_cost, 8);
      std::memcpy(r + at.bayes_risk, &fin.bayes_risk, 8);
      for (int j = 0; j < k; ++j) {
        const int32_t samples = env_->finished_samples(f, j), decl = env_->finished_declaration(f, j);
        const double conf = env_->finished_confidence(f, j);
        std::memcpy(r + at.samples + 4 * j, &samples, 4);
        std::memcpy(r + at.declaration + 4 * j, &decl, 4);
        std::memcpy(r + at.confidence + 8 * j, &conf, 8);
      }
    }
    return out;
  }

  ConfigPtr config_;
  uint64_t serial_;
  std::atomic<bool> stepping_{false};
  uint64_t seed_ = 1;
  int64_t max_episodes_ = -1;
  std::unique_ptr<VecEnv> env_;
  py::array_t<float> obs_, state_;
  py::array_t<uint8_t> legal_bytes_, active_bytes_, done_bytes_, live_bytes_;
  py::array legal_, active_, done_, live_;
  py::array_t<double> reward_;
  py::object result_type_;
  py::dtype finished_dtype_;
  FinishedLayout layout_{1};
  py::object empty_finished_;
  std::map<uint64_t, Acting> policies_;
};

// A Python callable as a TeamPolicy, for Evaluate: fn(observations, legal, active) returns the
// actions (one per agent slot) or (actions, declarations). The arrays are written by the env
// as VecEnv.step's are. Called with the GIL held; Evaluate itself runs without it.
class CallbackPolicy : public TeamPolicy {
 public:
  CallbackPolicy(py::object fn, std::string name, const EnvSpec& spec)
      : fn_(std::move(fn)), name_(std::move(name)), model_(WithObservationModel(spec).peer_evidence_model) {}
  std::string name() const override { return name_; }
  // It reads the observations, peer evidence included: the scenario's own increments.
  std::shared_ptr<const PeerEvidenceModel> observation_model() const override { return model_; }

  void Act(const VecEnv& env, std::span<int32_t> actions, std::span<int32_t> declarations) override {
    py::gil_scoped_acquire gil;
    const py::ssize_t slots = static_cast<py::ssize_t>(actions.size());
    const EnvSpec& spec = env.spec();
    if (obs_.size() != slots * spec.observation_size()) {
      obs_ = py::array_t<float>({slots, static_cast<py::ssize_t>(spec.observation_size())});
      legal_bytes_ = py::array_t<uint8_t>({slots, static_cast<py::ssize_t>(spec.num_actions())});
      active_bytes_ = py::array_t<uint8_t>(slots);
      legal_ = BoolView(legal_bytes_);
      active_ = BoolView(active_bytes_);
    }
    env.WriteObservations(std::span<float>(obs_.mutable_data(), obs_.size()));
    env.WriteLegalActions(std::span<uint8_t>(legal_bytes_.mutable_data(), legal_bytes_.size()));
    for (py::ssize_t i = 0; i < slots; ++i) active_bytes_.mutable_data()[i] = env.active(static_cast<int>(i)) ? 1 : 0;
    py::object out = fn_(obs_, legal_, active_);
    py::object a = out, d = py::none();
    if (py::isinstance<py::tuple>(out)) {
      auto t = out.cast<py::tuple>();
      if (t.size() != 2) throw py::type_error("policy '" + name_ + "': return actions or (actions, declarations)");
      a = t[0];
      d = t[1];
    }
    Copy(a, actions, "actions");
    if (d.is_none()) {
      std::fill(declarations.begin(), declarations.end(), kRuleDeclaration);
    } else {
      Copy(d, declarations, "declarations");
    }
  }

 private:
  void Copy(const py::object& values, std::span<int32_t> out, const char* what) const {
    py::array arr = py::array::ensure(values);
    if (!arr || (arr.dtype().kind() != 'i' && arr.dtype().kind() != 'u')) {
      throw py::type_error("policy '" + name_ + "': " + what + " must be an array of integers");
    }
    if (static_cast<size_t>(arr.size()) != out.size()) {
      throw std::invalid_argument("policy '" + name_ + "': " + what + ": " + std::to_string(arr.size()) +
                                  " values, need one per agent slot (" + std::to_string(out.size()) + ")");
    }
    auto ints = CheckedInt32(arr, "policy '" + name_ + "': " + what);
    std::copy_n(ints.data(), out.size(), out.begin());
  }

  py::object fn_;
  std::string name_;
  std::shared_ptr<const PeerEvidenceModel> model_;
  py::array_t<float> obs_;
  py::array_t<uint8_t> legal_bytes_, active_bytes_;
  py::array legal_, active_;
};

// A JSON value as the Python object json.loads would give (dict, list, str, int, float, bool, None).
py::object JsonToPython(const nlohmann::json& j) {
  switch (j.type()) {
    case nlohmann::json::value_t::object: {
      py::dict out;
      for (const auto& [key, value] : j.items()) out[py::str(key)] = JsonToPython(value);
      return out;
    }
    case nlohmann::json::value_t::array: {
      py::list out;
      for (const auto& value : j) out.append(JsonToPython(value));
      return out;
    }
    case nlohmann::json::value_t::string:
      return py::str(j.get<std::string>());
    case nlohmann::json::value_t::boolean:
      return py::bool_(j.get<bool>());
    case nlohmann::json::value_t::number_integer:
      return py::int_(j.get<int64_t>());
    case nlohmann::json::value_t::number_unsigned:
      return py::int_(j.get<uint64_t>());
    case nlohmann::json::value_t::number_float: {
      const double v = j.get<double>();
      if (!std::isfinite(v)) return py::none();  // as the JSON text writes it: null
      return py::float_(v);
    }
    default:
      return py::none();
  }
}

// `marla eval --json` for the given policies, as a dict: one policy gives EvalSummaryToJson plus
// seed and scenario; several give the sweep object (episodes, sweep, best, best_policy, paired_with).
py::object EvaluateToPython(ConfigPtr config, const std::vector<py::object>& policies, int64_t episodes, uint64_t seed,
                            int num_envs, bool greedy, const std::string& paired_with) {
  if (episodes < 1) throw std::invalid_argument("episodes = " + std::to_string(episodes) + ": must be >= 1");
  if (num_envs < 1) throw std::invalid_argument("num_envs = " + std::to_string(num_envs) + ": must be >= 1");
  if (policies.empty()) throw std::invalid_argument("policies: none given");
  const EnvSpec& spec = config->spec;
  // Every policy is made (and every spec checked) before the first runs, as the CLI does.
  std::vector<std::unique_ptr<TeamPolicy>> made;
  for (const auto& p : policies) {
    if (py::isinstance<py::str>(p)) {
      made.push_back(MakePolicy(p.cast<std::string>(), spec, seed, greedy));
    } else if (!py::isinstance<PolicyHandle>(p) && PyCallable_Check(p.ptr())) {
      const std::string name =
          py::hasattr(p, "name") ? py::str(p.attr("name")).cast<std::string>() : py::repr(p).cast<std::string>();
      made.push_back(std::make_unique<CallbackPolicy>(p, name, spec));
    } else {
      if (!py::isinstance<PolicyHandle>(p)) {
        throw py::type_error("policies: expected spec strings, marla.Policy objects or callables, got " +
                             py::repr(p).cast<std::string>());
      }
      auto& pp = p.cast<PolicyHandle&>();
      CheckSameEnv(*pp.config, *config, "policy '" + pp.name + "'");
      made.push_back(pp.make(spec));
    }
  }
  int reference = -1;
  if (!paired_with.empty()) {
    for (size_t i = 0; i < made.size(); ++i) {
      if (made[i]->name() == paired_with) reference = static_cast<int>(i);
    }
    if (reference < 0) {
      std::string names;
      for (const auto& m : made) names += (names.empty() ? "" : ", ") + m->name();
      throw std::invalid_argument("paired_with = '" + paired_with + "': not one of the evaluated policies (" + names +
                                  ")");
    }
  }
  std::vector<EvalSummary> rows;
  for (auto& policy : made) {
    EvalOptions options;
    options.episodes = episodes;
    options.seed = seed;
    options.num_envs = num_envs;
    // Ctrl-C: Python's signal handler only sets a flag; look at it now and then.
    options.on_progress = [](int64_t) {
      py::gil_scoped_acquire gil;
      if (PyErr_CheckSignals() != 0) throw py::error_already_set();
    };
    py::gil_scoped_release release;
    rows.push_back(Evaluate(spec, *policy, options));
  }
  return JsonToPython(EvalResultsToJson(spec, rows, episodes, seed, reference));
}

}  // namespace
}  // namespace marla

PYBIND11_MODULE(_marla, m) {
  using namespace marla;
  m.doc() = "MARLA's simulator, policies and evaluator (see python/marla/__init__.py)";

  // Configuration and policy-spec mistakes are the caller's values: ValueError, whose message
  // names the source, the field and the value (ConfigError's own text).
  py::register_exception_translator([](std::exception_ptr p) {
    try {
      if (p) std::rethrow_exception(p);
    } catch (const ConfigError& e) {
      PyErr_SetString(PyExc_ValueError, e.what());
    } catch (const PolicySpecError& e) {
      PyErr_SetString(PyExc_ValueError, e.what());
    }
  });

  py::module_ collections = py::module_::import("collections");
  m.attr("StepResult") = collections.attr("namedtuple")(
      "StepResult", py::make_tuple("observations", "states", "legal", "active", "rewards", "dones", "finished"));
  m.attr("StepResult").attr("__module__") = "marla";
  step_result_type = new py::object(m.attr("StepResult"));  // lives as long as the process
  m.attr("RULE_DECLARATION") = kRuleDeclaration;
  m.attr("NOT_MINE") = kNotMine;
  m.attr("NO_MESSAGE") = kNoMessage;

  py::class_<ConfigHandle, std::shared_ptr<ConfigHandle>>(m, "Config", "A validated experiment config (load_config)")
      .def_property_readonly("source", [](const ConfigHandle& c) { return c.source; })
      .def_property_readonly("name", [](const ConfigHandle& c) { return c.config.name(); })
      .def_property_readonly("seed", [](const ConfigHandle& c) { return c.config.seed(); })
      .def_property_readonly("num_processes", [](const ConfigHandle& c) { return c.spec.num_processes; })
      .def_property_readonly("num_agents", [](const ConfigHandle& c) { return c.spec.num_agents; })
      .def_property_readonly("num_actions", [](const ConfigHandle& c) { return c.spec.num_actions(); })
      .def_property_readonly("stop_action", [](const ConfigHandle& c) { return c.spec.stop_action(); })
      .def_property_readonly("observation_size", [](const ConfigHandle& c) { return c.spec.observation_size(); })
      .def_property_readonly("global_state_size", [](const ConfigHandle& c) { return c.spec.global_state_size(); })
      .def_property_readonly("anomaly_mean", [](const ConfigHandle& c) { return c.spec.anomaly_mean; })
      .def_property_readonly("noise_std", [](const ConfigHandle& c) { return c.spec.noise_std; })
      .def_property_readonly("sampling_cost", [](const ConfigHandle& c) { return c.spec.sampling_cost; })
      .def_property_readonly("terminal_cost", [](const ConfigHandle& c) { return c.spec.terminal_cost; })
      .def_property_readonly("horizon", [](const ConfigHandle& c) { return c.spec.horizon; })
      .def_property_readonly("horizon_penalty", [](const ConfigHandle& c) { return c.spec.horizon_penalty; })
      .def_property_readonly("messages", [](const ConfigHandle& c) { return MessageScheme_Name(c.spec.messages); })
      .def_property_readonly("declaration",
                             [](const ConfigHandle& c) { return DeclarationRule_Name(c.spec.declaration); })
      .def_property_readonly("access", [](const ConfigHandle& c) { return c.spec.access; })
      .def_property_readonly("prior", [](const ConfigHandle& c) { return c.spec.prior; })
      .def_property_readonly("message_bits", [](const ConfigHandle& c) { return c.spec.message_bits(); })
      .def_property_readonly(
          "text", [](const ConfigHandle& c) { return ConfigToText(c.config); },
          "The effective config in protobuf text format (defaults filled in)")
      .def("describe", [](const ConfigHandle& c) { return c.spec.Describe(); })
      .def("with_sampling_cost", &WithSamplingCost, py::arg("sampling_cost"),
           "The same config with env.sampling_cost replaced (as marla eval --sampling-cost)")
      .def("__repr__",
           [](const ConfigHandle& c) { return "<marla.Config " + c.source + ": " + c.spec.Describe() + ">"; });

  m.def("_load_config_text", &LoadConfigText, py::arg("text"), py::arg("source") = "<string>",
        "A validated config from protobuf text (marla.load_config)");
  m.def("_load_config_file", &LoadConfigFile, py::arg("path"), "A validated config from a file (marla.load_config)");

  py::class_<PolicyHandle, std::shared_ptr<PolicyHandle>>(m, "Policy", "A team policy (marla.policy)")
      .def_property_readonly("name", [](const PolicyHandle& p) { return p.name; })
      .def_property_readonly("config", [](const PolicyHandle& p) { return p.config; })
      .def_property_readonly("decentralized", [](const PolicyHandle& p) { return p.decentralized; })
      .def(
          "act", [](PolicyHandle& p, VecEnvHandle& env) { return env.Act(p); }, py::arg("env"),
          "actions, declarations (int32, one per agent slot) for env's current state. The arrays are\n"
          "kept per (env, policy) and overwritten by the next act(); pass them to env.step().")
      .def("__repr__", [](const PolicyHandle& p) { return "<marla.Policy " + p.name + ">"; });
  m.def("_policy", &MakePolicyHandle, py::arg("spec"), py::arg("config"), py::arg("seed"), py::arg("greedy"),
        py::arg("refit_observation_model") = false, py::arg("other_scenario") = false,
        "The policy of a spec string (marla.policy documents it)");

  py::class_<VecEnvHandle>(m, "VecEnv", py::dynamic_attr(),
                           "num_envs episodes of one scenario stepped together (marla.VecEnv documents the arrays)")
      .def(py::init<ConfigPtr, int, uint64_t, int64_t, int64_t>(), py::arg("config"), py::arg("num_envs"),
           py::arg("seed"), py::arg("max_episodes") = -1, py::arg("first_episode") = 0)
      .def(
          "reset",
          [](VecEnvHandle& v, std::optional<uint64_t> seed, int64_t first_episode) {
            return v.Reset(seed, std::nullopt, first_episode);
          },
          py::arg("seed") = py::none(), py::arg("first_episode") = 0,
          "Starts episodes first_episode, first_episode + 1, ... of `seed` (default: the env's) afresh and\n"
          "returns the first StepResult; policies' memories of this env end.")
      .def("step", &VecEnvHandle::Step, py::arg("actions"), py::arg("declarations") = py::none(),
           "Applies one action per agent slot (int32; a sampled process, or the stop action) and, under\n"
           "LEARNED declarations, the declarations (RULE_DECLARATION defers to the rule). Returns the\n"
           "StepResult; its arrays are the env's own, rewritten by the next step. Runs without the GIL,\n"
           "so threads stepping envs of their own run in parallel; stepping one env from two threads at\n"
           "once raises RuntimeError.")
      .def("fill_idle_slots", &VecEnvHandle::FillIdleSlots,
           "Starts episodes in slots left idle (after max_episodes was raised)")
      .def_property("max_episodes", &VecEnvHandle::max_episodes, &VecEnvHandle::set_max_episodes)
      .def_property_readonly("next_episode", [](const VecEnvHandle& v) { return v.env().next_episode(); })
      .def_property_readonly("seed", &VecEnvHandle::seed)
      .def_property_readonly("config", &VecEnvHandle::config)
      .def_property_readonly("num_envs", [](const VecEnvHandle& v) { return v.env().num_envs(); })
      .def_property_readonly("num_agents", [](const VecEnvHandle& v) { return v.env().num_agents(); })
      .def_property_readonly("num_slots",
                             [](const VecEnvHandle& v) { return v.env().num_envs() * v.env().num_agents(); })
      .def_property_readonly("num_processes", [](const VecEnvHandle& v) { return v.env().num_processes(); })
      .def_property_readonly("num_actions", [](const VecEnvHandle& v) { return v.env().spec().num_actions(); })
      .def_property_readonly("observation_size",
                             [](const VecEnvHandle& v) { return v.env().spec().observation_size(); })
      .def_property_readonly("global_state_size",
                             [](const VecEnvHandle& v) { return v.env().spec().global_state_size(); })
      .def_property_readonly("any_live", [](const VecEnvHandle& v) { return v.env().any_live(); })
      .def_property_readonly(
          "symbol_phase", [](const VecEnvHandle& v) { return v.env().symbol_phase(); },
          "env.symbols_after_sample: whether the next step takes the symbols of the agents that sampled "
          "(every symbol with base action 0 is legal then)")
      .def_property_readonly("observations", &VecEnvHandle::observations)
      .def_property_readonly("states", &VecEnvHandle::states)
      .def_property_readonly("legal", &VecEnvHandle::legal)
      .def_property_readonly("active", &VecEnvHandle::active)
      .def_property_readonly("live", &VecEnvHandle::live)
      .def(
          "episode_indices",
          [](const VecEnvHandle& v) { return v.PerEnv<int64_t>([&](int e) { return v.env().episode_index(e); }); },
          "The episode index each env is playing (int64, one per env)")
      .def(
          "episode_steps",
          [](const VecEnvHandle& v) { return v.PerEnv<int32_t>([&](int e) { return v.env().steps(e); }); },
          "Rounds played so far in each env's episode")
      .def(
          "anomalies",
          [](const VecEnvHandle& v) { return v.PerEnv<int32_t>([&](int e) { return v.env().anomaly(e); }); },
          "Ground truth of each env's episode (for tests and analysis; a policy must not read it)")
      .def(
          "samples",
          [](const VecEnvHandle& v) { return v.PerSlot<int32_t>([&](int s) { return v.env().samples(s); }); },
          "Samples each agent slot has taken in its episode")
      .def(
          "message_symbols",
          [](const VecEnvHandle& v) { return v.PerSlot<int32_t>([&](int s) { return v.env().message_symbol(s); }); },
          "The message symbol each agent slot sent this round (its sampled process, or M + declaration)")
      .def(
          "received_symbols",
          [](const VecEnvHandle& v) {
            const VecEnv& env = v.env();
            const int k_agents = env.num_agents();
            py::array_t<int32_t> out(
                {static_cast<py::ssize_t>(env.num_envs()) * k_agents, static_cast<py::ssize_t>(k_agents)});
            int32_t* data = out.mutable_data();
            for (int s = 0; s < env.num_envs() * k_agents; ++s) {
              for (int j = 0; j < k_agents; ++j) {
                data[static_cast<size_t>(s) * k_agents + j] =
                    j == s % k_agents ? kNoMessage : env.received_symbol(s, j);
              }
            }
            return out;
          },
          "[slot, peer]: what each agent slot received from each peer this round (-1: nothing, and on the diagonal)");

  m.def("_expand_sweep", &ExpandSweep, py::arg("sweep"),
        "marla eval --sweep's list: \"threshold:0.9,0.95,fusion:0.9\" (a bare number keeps the kind)");
  m.def("_evaluate", &EvaluateToPython, py::arg("config"), py::arg("policies"), py::arg("episodes"), py::arg("seed"),
        py::arg("num_envs"), py::arg("greedy"), py::arg("paired_with"),
        "What marla eval --json writes, as a dict built in C++ (marla.evaluate documents it); runs without the GIL");
}
