// PpoLearner's LibTorch side (learner/ppo_learner.h). Over 400 lines because the update, its
// guards against non-finite minibatches and the undo of a failed update share the modules and
// the optimizer state; splitting them would put that state behind another interface.
#include "learner/ppo_learner.h"

#include <torch/torch.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <numeric>
#include <optional>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#include "env/config.h"
#include "env/rng.h"
#include "learner/data_parallel.h"
#include "learner/expected_terminal_cost.h"
#include "learner/fused_adam.h"
#include "learner/fused_ops.h"
#include "learner/ppo_batch.h"
#include "learner/ppo_loss.h"
#include "learner/ppo_math.h"
#include "learner/torch_actor.h"
#include "policies/actor.h"
#include "process/heap.h"

namespace marla {
namespace {

// The legal masks of `rows` rows of `num_actions` bytes as the actor's logits are trained on:
// whole, or for factored logits only the first `width` (the base actions with symbol 0; every
// symbol goes with the same ones, as a VecEnv writes them and CheckBatchFitsScenario checks).
torch::Tensor TrainingMask(const std::vector<uint8_t>& legal, int64_t rows, int num_actions, int width) {
  return torch::from_blob(const_cast<uint8_t*>(legal.data()), {rows, num_actions}, torch::kUInt8)
      .slice(1, 0, width)
      .to(torch::kBool)
      .contiguous();
}

torch::nn::Sequential MakeMlp(int inputs, const google::protobuf::RepeatedField<int32_t>& hidden, int outputs,
                              bool orthogonal, double output_gain) {
  torch::nn::Sequential net;
  int width = inputs;
  auto add_linear = [&](int out, double gain) {
    net->push_back(MakeLinear(width, out, orthogonal, gain));
    width = out;
  };
  for (int h : hidden) {
    add_linear(h, std::sqrt(2.0));
    net->push_back(torch::nn::Functional(Tanh));  // no parameters: the checkpoint's names are unchanged
  }
  add_linear(outputs, output_gain);
  return net;
}

// The critic's forward pass, each hidden Linear layer and the tanh after it fused (DenseTanh):
// the same function as critic->forward(x).
torch::Tensor CriticForward(const torch::nn::Sequential& critic, const torch::Tensor& x) {
  torch::Tensor y = x;
  const auto layers = critic->children();
  for (size_t i = 0; i < layers.size(); ++i) {
    auto* linear = layers[i]->as<torch::nn::Linear>();
    if (linear == nullptr) continue;  // a tanh, fused into the layer before it
    y = i + 1 < layers.size() ? DenseTanh(y, linear->weight, linear->bias) : linear->forward(y);
  }
  return y;
}

std::string SaveToBytes(const std::function<void(std::ostream&)>& save) {
  std::ostringstream out;
  save(out);
  return out.str();
}

}  // namespace

struct PpoLearner::Impl {
  EnvSpec spec;
  PpoConfig ppo;
  uint64_t seed;
  TorchActor actor{nullptr};
  torch::nn::Sequential critic{nullptr};
  std::unique_ptr<torch::optim::Adam> optimizer;
  double kl_coeff;
  uint64_t version = 0;
  int critic_only_updates = 0;            // left after a warm start: the actor is frozen meanwhile
  std::optional<uint64_t> lr_dropped_at;  // ppo.lr_drop_fraction: the version first trained at it

  // What an update changes, saved before it so a failed update can be undone bit for bit.
  struct Saved {
    std::vector<torch::Tensor> parameters;
    std::string optimizer;
    int critic_only_updates;
    std::optional<uint64_t> lr_dropped_at;
  };
  Saved Save() const {
    torch::NoGradGuard no_grad;
    Saved saved;
    for (const auto& p : Parameters()) saved.parameters.push_back(p.detach().clone());
    saved.optimizer = SaveToBytes([&](std::ostream& out) { torch::save(*optimizer, out); });
    saved.critic_only_updates = critic_only_updates;
    saved.lr_dropped_at = lr_dropped_at;
    return saved;
  }
  void Restore(const Saved& saved) {
    torch::NoGradGuard no_grad;
    auto params = Parameters();
    for (size_t i = 0; i < params.size(); ++i) params[i].copy_(saved.parameters[i]);
    std::istringstream in(saved.optimizer);
    torch::load(*optimizer, in);
    critic_only_updates = saved.critic_only_updates;
    lr_dropped_at = saved.lr_dropped_at;
  }
  bool ParametersFinite() const {
    for (const auto& p : Parameters()) {
      if (!torch::isfinite(p).all().item<bool>()) return false;
    }
    return true;
  }

  std::vector<torch::Tensor> Parameters() const {
    auto params = actor->parameters();
    auto critic_params = critic->parameters();
    params.insert(params.end(), critic_params.begin(), critic_params.end());
    return params;
  }

  // The steps of one Update (ppo_learner.cc, below it).
  struct UpdateInputs;
  UpdateInputs MakeUpdateInputs(const TrajectoryBatch& batch, std::vector<float>& critic_rows, int critic_width,
                                double* explained_variance);
  int64_t RunEpochs(const UpdateInputs& in, int64_t n, bool critic_only, UpdateStats* stats);
  // One minibatch's (rank's shard `idx` of `minibatch`) PPO terms, value term and the loss the
  // step descends (the value term alone when `critic_only`).
  struct MinibatchLoss {
    PpoLossTerms terms;
    torch::Tensor value_term, loss;
  };
  MinibatchLoss MinibatchLossOf(const UpdateInputs& in, const Minibatch& minibatch, const torch::Tensor& idx,
                                bool critic_only);
  // Backpropagates `mb` (its shard scaled by `parallel_share` and all-reduced over the ranks; 0:
  // one rank) and takes the clipped Adam step; the minibatch's terms, or nothing when its loss or
  // gradient was not finite and no step was taken.
  struct MinibatchTerms {
    double clip_fraction = 0, kl = 0, surrogate = 0, value = 0, entropy = 0;
  };
  std::optional<MinibatchTerms> StepMinibatch(const MinibatchLoss& mb, double parallel_share,
                                              const std::vector<torch::Tensor>& params, std::vector<float>& reduced);
  std::array<double, 6> AllReduceMinibatch(const std::vector<torch::Tensor>& params, const torch::Tensor& loss,
                                           const PpoLossTerms& terms, const torch::Tensor& value_term, double share,
                                           std::vector<float>& buffer);

  DataParallelGroup* data_parallel = nullptr;  // SetDataParallel; nullptr: one rank
};

PpoLearner::PpoLearner(const EnvSpec& spec, const PpoConfig& ppo, uint64_t seed) : impl_(std::make_unique<Impl>()) {
  torch::set_num_threads(ppo.num_threads());
  KeepLargeBuffersOnTheHeap();
  impl_->spec = spec;
  impl_->ppo = ppo;
  impl_->seed = seed;
  impl_->kl_coeff = ppo.kl_coeff();
  torch::manual_seed(DeriveSeed(seed, 0x1EA7) & 0x7FFFFFFFFFFFFFFFull);
  impl_->actor = TorchActor(spec, ppo);
  // With the posterior in the declaration logits the M "declare i" logits are b + ln p_i, so
  // they stop like one action of logit b (sum_i p_i = 1).
  const int m = spec.num_processes, declarations = spec.base_actions() - m;
  const bool from_posterior = impl_->actor->declares_from_posterior();
  const int n_stop = from_posterior ? 1 : declarations;
  if (ppo.initial_stop_probability() > 0) {
    // P(stop) = n_stop e^b / (n_stop e^b + n_sample) = p  =>  e^b = p n_sample / ((1 - p) n_stop).
    const double p = ppo.initial_stop_probability();
    impl_->actor->SetStopBias(std::log(p * m / ((1.0 - p) * n_stop)));
  } else if (ppo.initial_stop_probability() == 0 && n_stop > 1) {
    // Several stop actions (LEARNED) share one action's probability: e^b = 1 / n_stop.
    impl_->actor->SetStopBias(-std::log(static_cast<double>(n_stop)));
  } else if (ppo.initial_stop_probability() < 0 && from_posterior) {
    // Uniform over all actions at a uniform posterior: b + ln(1 / M) = 0.
    impl_->actor->SetStopBias(std::log(static_cast<double>(declarations)));
  }
  impl_->critic =
      MakeMlp(spec.global_state_size() + spec.num_agents + (ppo.critic_sees_anomaly() ? spec.num_processes : 0) +
                  (ppo.critic_log_odds() ? spec.num_agents * spec.num_processes : 0),
              ppo.critic_hidden(), 1, ppo.orthogonal_init(), 1.0);
  impl_->optimizer = std::make_unique<torch::optim::Adam>(impl_->Parameters(), torch::optim::AdamOptions(ppo.lr()));
}

PpoLearner::~PpoLearner() = default;

uint64_t PpoLearner::policy_version() const { return impl_->version; }
double PpoLearner::kl_coeff() const { return impl_->kl_coeff; }
std::optional<uint64_t> PpoLearner::lr_dropped_at_version() const { return impl_->lr_dropped_at; }

ActorWeights PpoLearner::ExportActor() const {
  ActorWeights w = impl_->actor->Export();
  w.set_policy_version(impl_->version);
  return w;
}

ImitationStats PpoLearner::Imitate(const Demonstrations& demo, int epochs, int minibatch, double lr) {
  Impl& m = *impl_;
  // Most teachers name base actions (a classical rule sends symbol 0 under LEARNED_SYMBOLS): the
  // actor imitates their marginal over its symbols, so imitation teaches it nothing about what to
  // send. A teacher that sends symbols of its own (fusion-code) is imitated action and symbol.
  const int symbols = m.spec.learned_symbols(), base_actions = m.spec.base_actions();
  const int64_t n = demo.rows();
  const bool teacher_sends =
      symbols > 1 && std::any_of(demo.action.begin(), demo.action.end(), [&](int32_t a) { return a >= base_actions; });
  // On the rows given (their TrainingMask): the clone's mean negative log-likelihood of the demonstrated actions, over
  // the joint actions or (teacher_sends false) over the base actions, marginal over the symbols;
  // and its most likely action. The equivariant actor's factored logits give both without the
  // joint ones: a pair's log-probability is the sum of its factors', the marginal the base's.
  const bool factored = m.actor->factored();
  struct Fit {
    torch::Tensor nll, predicted;
  };
  const auto Imitated = [&](const torch::Tensor& rows_obs, const torch::Tensor& rows_legal,
                            const torch::Tensor& rows_actions) {
    const ActionLogits logits = m.actor->ForwardHeads(m.actor->Prepare(rows_obs));
    if (factored) {
      const auto base = torch::log_softmax(MaskLogits(logits.base, rows_legal), -1);
      if (!teacher_sends) return Fit{torch::nn::functional::nll_loss(base, rows_actions), base.argmax(1)};
      const auto symbol = torch::log_softmax(logits.symbols, -1);
      const auto taken = base.gather(1, rows_actions.remainder(base_actions).unsqueeze(1)) +
                         symbol.gather(1, rows_actions.div(base_actions, "floor").unsqueeze(1));
      return Fit{-taken.mean(), symbol.argmax(1) * base_actions + base.argmax(1)};
    }
    auto log_prob = torch::log_softmax(MaskLogits(logits.base, rows_legal), -1);
    if (symbols > 1 && !teacher_sends) log_prob = log_prob.view({log_prob.size(0), symbols, base_actions}).logsumexp(1);
    return Fit{torch::nn::functional::nll_loss(log_prob, rows_actions), log_prob.argmax(1)};
  };
  const int obs_size = m.spec.observation_size(), a_size = m.spec.num_actions();
  if (n < 1 || demo.observation_size != obs_size || demo.num_actions != a_size ||
      static_cast<int64_t>(demo.observation.size()) != n * obs_size ||
      static_cast<int64_t>(demo.legal.size()) != n * a_size) {
    throw std::invalid_argument("PpoLearner::Imitate: demonstrations do not fit the scenario");
  }
  for (int64_t i = 0; i < n; ++i) {
    if (demo.action[i] < 0 || demo.action[i] >= a_size || !demo.legal[i * a_size + demo.action[i]]) {
      throw std::invalid_argument("PpoLearner::Imitate: row " + std::to_string(i) + " has an illegal action");
    }
  }
  const auto obs = torch::from_blob(const_cast<float*>(demo.observation.data()), {n, obs_size}, torch::kFloat32);
  const auto legal = TrainingMask(demo.legal, n, a_size, factored ? base_actions : a_size);
  const auto actions = torch::from_blob(const_cast<int32_t*>(demo.action.data()), {n}, torch::kInt32).to(torch::kInt64);
  torch::optim::Adam optimizer(m.actor->parameters(), torch::optim::AdamOptions(lr));
  std::vector<int64_t> order(n);
  std::iota(order.begin(), order.end(), 0);
  std::mt19937_64 shuffle_rng(DeriveSeed(m.seed, 0xC10E));
  const int64_t mb = std::clamp<int64_t>(minibatch, 1, n);
  ImitationStats stats;
  for (int epoch = 0; epoch < epochs; ++epoch) {
    std::shuffle(order.begin(), order.end(), shuffle_rng);
    double loss_sum = 0;
    int64_t count = 0;
    for (int64_t start = 0; start < n; start += mb) {
      const int64_t len = std::min(mb, n - start);
      const auto idx = torch::from_blob(order.data() + start, {len}, torch::kInt64);
      const auto loss =
          Imitated(obs.index_select(0, idx), legal.index_select(0, idx), actions.index_select(0, idx)).nll;
      optimizer.zero_grad();
      loss.backward();
      if (m.ppo.max_grad_norm() > 0) torch::nn::utils::clip_grad_norm_(m.actor->parameters(), m.ppo.max_grad_norm());
      optimizer.step();
      loss_sum += loss.item<double>() * len;
      count += len;
    }
    (epoch == 0 ? stats.first_epoch_loss : stats.last_epoch_loss) = loss_sum / count;
    if (epochs == 1) stats.last_epoch_loss = stats.first_epoch_loss;
  }
  {
    torch::NoGradGuard no_grad;
    const auto predicted = Imitated(obs, legal, actions).predicted;
    stats.accuracy = predicted.eq(actions).to(torch::kFloat32).mean().item<double>();
  }
  ++m.version;
  m.critic_only_updates = m.ppo.critic_warmup_updates();
  return stats;
}

std::vector<float> PpoLearner::ActorLogits(const std::vector<float>& observations, int batch,
                                           const std::vector<uint8_t>& last) const {
  torch::NoGradGuard no_grad;
  auto x = torch::from_blob(const_cast<float*>(observations.data()), {batch, impl_->spec.observation_size()},
                            torch::kFloat32);
  torch::Tensor y;
  if (impl_->actor->recurrent() && !last.empty()) {
    if (static_cast<int>(last.size()) != batch) throw std::invalid_argument("PpoLearner::ActorLogits: last per row");
    const auto layout = SequenceLayout::FromLengths(SequenceLayout::TrajectoryLengths(last.data(), batch));
    y = impl_->actor->ForwardSequences(impl_->actor->Prepare(x), layout, {}).contiguous();
  } else {
    y = impl_->actor->forward(x).contiguous();
  }
  return std::vector<float>(y.data_ptr<float>(), y.data_ptr<float>() + y.numel());
}

// The batch as tensors, and what the policy and critic before the update make of it.
struct PpoLearner::Impl::UpdateInputs {
  torch::Tensor obs, state, legal, actions, behaviour_log_prob;
  ActorInputs actor_inputs;  // what the actor computes from obs before its parameters
  // Recurrent actors: the chunks the epochs backpropagate through (first row, length), trajectory
  // by trajectory, and the state before each under the policy before the update ([C, M, H]).
  std::vector<int64_t> chunk_start, chunk_length;
  torch::Tensor chunk_memory;
  torch::Tensor old_values;
  OldPolicy old_policy;
  torch::Tensor adv, ret;  // GAE advantages (normalised when asked) and value targets
};

PpoLearner::Impl::UpdateInputs PpoLearner::Impl::MakeUpdateInputs(const TrajectoryBatch& batch,
                                                                  std::vector<float>& critic_rows, int critic_width,
                                                                  double* explained_variance) {
  const int64_t n = batch.steps();
  const int obs_size = spec.observation_size(), a_size = spec.num_actions();
  UpdateInputs in;
  in.obs = torch::from_blob(const_cast<float*>(batch.observation.data()), {n, obs_size}, torch::kFloat32);
  in.state = torch::from_blob(critic_rows.data(), {n, critic_width}, torch::kFloat32);
  in.legal = TrainingMask(batch.legal, n, a_size, actor->factored() ? spec.base_actions() : a_size);
  in.actions = torch::from_blob(const_cast<int32_t*>(batch.action.data()), {n}, torch::kInt32).to(torch::kInt64);
  in.behaviour_log_prob = torch::from_blob(const_cast<float*>(batch.log_prob.data()), {n}, torch::kFloat32);
  {
    torch::NoGradGuard no_grad;
    in.old_values = CriticForward(critic, in.state).squeeze(1).contiguous();
    in.actor_inputs = actor->Prepare(in.obs);
    ActionLogits logits;
    if (actor->recurrent()) {
      const std::vector<int64_t> lengths = SequenceLayout::TrajectoryLengths(batch.last.data(), n);
      logits = actor->ForwardSequenceHeads(in.actor_inputs, SequenceLayout::FromLengths(lengths), {},
                                           ppo.recurrent_chunk(), &in.chunk_memory);
      int64_t start = 0;
      for (const int64_t length : lengths) {
        for (int64_t at = 0; at < length; at += ppo.recurrent_chunk()) {
          in.chunk_start.push_back(start + at);
          in.chunk_length.push_back(std::min<int64_t>(ppo.recurrent_chunk(), length - at));
        }
        start += length;
      }
    } else {
      logits = actor->ForwardHeads(in.actor_inputs);
    }
    in.old_policy = OldPolicy::FromLogits(logits, in.legal);
  }
  std::vector<float> reward = batch.reward;
  if (ppo.expected_terminal_cost()) ReplaceTerminalCostsByExpectation(spec, batch, reward);
  std::vector<float> advantages, returns;
  ComputeGae(reward, std::span<const float>(in.old_values.data_ptr<float>(), n), batch.last, ppo.gamma(),
             ppo.gae_lambda(), advantages, returns);
  in.adv = torch::from_blob(advantages.data(), {n}, torch::kFloat32).clone();
  in.ret = torch::from_blob(returns.data(), {n}, torch::kFloat32).clone();
  if (ppo.normalize_advantages() && n > 1) in.adv = (in.adv - in.adv.mean()) / (in.adv.std() + 1e-8);
  const double var_ret = in.ret.var().item<double>();
  *explained_variance = var_ret > 0 ? 1.0 - (in.ret - in.old_values).var().item<double>() / var_ret : 0.0;
  return in;
}

// Data-parallel ranks: sums this rank's gradients (already scaled by its share of the
// minibatch) and its loss terms over the ranks in one all-reduce, writes the sums back as the
// gradients, and returns the minibatch's loss, KL, surrogate, value term, entropy and clip
// fraction. `buffer` is scratch reused across minibatches.
std::array<double, 6> PpoLearner::Impl::AllReduceMinibatch(const std::vector<torch::Tensor>& params,
                                                           const torch::Tensor& loss, const PpoLossTerms& terms,
                                                           const torch::Tensor& value_term, double share,
                                                           std::vector<float>& buffer) {
  buffer.clear();
  for (const auto& p : params) {
    if (!p.grad().defined()) continue;
    const auto g = p.grad().contiguous();
    buffer.insert(buffer.end(), g.data_ptr<float>(), g.data_ptr<float>() + g.numel());
  }
  const size_t terms_at = buffer.size();
  {
    torch::NoGradGuard no_grad;
    for (const double v :
         {loss.item<double>(), terms.kl.item<double>(), terms.surrogate.item<double>(), value_term.item<double>(),
          terms.entropy.item<double>(), terms.clip_fraction.item<double>()}) {
      buffer.push_back(static_cast<float>(v * share));
    }
  }
  data_parallel->AllReduceSum(buffer.data(), static_cast<int64_t>(buffer.size()), "the minibatch gradients");
  size_t at = 0;
  for (const auto& p : params) {
    if (!p.grad().defined()) continue;
    auto g = p.grad();  // may be a strided view: copied back by shape, not by bytes
    g.copy_(torch::from_blob(buffer.data() + at, g.sizes(), torch::kFloat32));
    at += static_cast<size_t>(g.numel());
  }
  std::array<double, 6> sums{};
  for (size_t t = 0; t < sums.size(); ++t) sums[t] = buffer[terms_at + t];
  return sums;
}

PpoLearner::Impl::MinibatchLoss PpoLearner::Impl::MinibatchLossOf(const UpdateInputs& in, const Minibatch& minibatch,
                                                                  const torch::Tensor& idx, bool critic_only) {
  ActionLogits logits;
  if (actor->recurrent()) {  // whole chunks (SetDataParallel refuses ranks), each from its state before the update
    std::vector<int64_t> lengths;
    for (const int64_t chunk : minibatch.chunks) lengths.push_back(in.chunk_length[chunk]);
    const auto chunks = torch::from_blob(const_cast<int64_t*>(minibatch.chunks.data()),
                                         {static_cast<int64_t>(minibatch.chunks.size())}, torch::kInt64);
    logits = actor->ForwardSequenceHeads(in.actor_inputs.Rows(idx), SequenceLayout::FromLengths(lengths),
                                         in.chunk_memory.index_select(0, chunks));
  } else {
    logits = actor->ForwardHeads(in.actor_inputs.Rows(idx));
  }
  MinibatchLoss out{
      ComputePpoLoss(logits, in.legal.index_select(0, idx), in.old_policy.Rows(idx), in.actions.index_select(0, idx),
                     in.behaviour_log_prob.index_select(0, idx), in.adv.index_select(0, idx), ppo.clip()),
      {},
      {}};
  const auto values = CriticForward(critic, in.state.index_select(0, idx)).squeeze(1);
  const auto ret_mb = in.ret.index_select(0, idx);
  auto value_loss = (values - ret_mb).pow(2);
  if (ppo.value_clip() > 0) {
    const auto old_v = in.old_values.index_select(0, idx);
    const auto clipped = old_v + torch::clamp(values - old_v, -ppo.value_clip(), ppo.value_clip());
    value_loss = torch::max(value_loss, (clipped - ret_mb).pow(2));
  }
  out.value_term = 0.5 * value_loss.mean();
  out.loss = critic_only ? ppo.vf_coeff() * out.value_term
                         : out.terms.surrogate + kl_coeff * out.terms.kl + ppo.vf_coeff() * out.value_term -
                               ppo.entropy_coeff() * out.terms.entropy;
  return out;
}

std::optional<PpoLearner::Impl::MinibatchTerms> PpoLearner::Impl::StepMinibatch(
    const MinibatchLoss& mb, double parallel_share, const std::vector<torch::Tensor>& params,
    std::vector<float>& reduced) {
  MinibatchTerms out;
  if (parallel_share == 0.0) {
    if (!std::isfinite(mb.loss.item<double>())) return std::nullopt;  // bad data in this minibatch: no step
    mb.loss.backward();
  } else {
    // Every rank must make the same choice: the loss that decides is the sum over the shards,
    // known only after the all-reduce, so each rank backpropagates first.
    (mb.loss * parallel_share).backward();
    const std::array<double, 6> sums =
        AllReduceMinibatch(params, mb.loss, mb.terms, mb.value_term, parallel_share, reduced);
    if (!std::isfinite(sums[0])) {
      optimizer->zero_grad();
      return std::nullopt;
    }
    out = {sums[5], sums[1], sums[2], sums[3], sums[4]};
  }
  // Clips, steps and zeroes the gradients for the next minibatch; a non-finite gradient changes
  // nothing (an infinite bound only measures the norm).
  const double grad_norm = ClippedAdamStep(
      *optimizer, ppo.max_grad_norm() > 0 ? ppo.max_grad_norm() : std::numeric_limits<double>::infinity());
  if (!std::isfinite(grad_norm)) return std::nullopt;
  if (parallel_share == 0.0) {
    torch::NoGradGuard no_grad;
    out = {mb.terms.clip_fraction.item<double>(), mb.terms.kl.item<double>(), mb.terms.surrogate.item<double>(),
           mb.value_term.item<double>(), mb.terms.entropy.item<double>()};
  }
  return out;
}

// The epochs of minibatch steps; returns how many steps were taken and fills the loss sums
// of *stats (divided by that count by the caller) and its skipped_minibatches.
int64_t PpoLearner::Impl::RunEpochs(const UpdateInputs& in, int64_t n, bool critic_only, UpdateStats* stats) {
  const bool recurrent = actor->recurrent();
  std::vector<int64_t> order(recurrent ? static_cast<int64_t>(in.chunk_start.size()) : n);
  std::iota(order.begin(), order.end(), 0);
  std::mt19937_64 shuffle_rng(DeriveSeed(seed, 0x5F1E, version));
  const int64_t mb = std::min<int64_t>(ppo.minibatch(), n);
  const auto params = Parameters();
  const bool parallel = data_parallel != nullptr && data_parallel->ranks() > 1;
  if (parallel && mb < data_parallel->ranks()) {
    throw std::invalid_argument("PpoLearner::Update: a minibatch of " + std::to_string(mb) +
                                " rows cannot be shared by " + std::to_string(data_parallel->ranks()) +
                                " learner ranks");
  }
  std::vector<float> reduced;  // parallel: the gradients, then the loss terms, summed over the ranks
  double kl_sum = 0, policy_sum = 0, value_sum = 0, entropy_sum = 0, clip_sum = 0;
  int64_t minibatches = 0;
  optimizer->zero_grad();  // from here each minibatch leaves the gradients at zero
  for (int epoch = 0; epoch < ppo.epochs(); ++epoch) {
    const bool single = n < mb && !recurrent;
    for (const Minibatch& minibatch : EpochMinibatches(n, mb, in.chunk_start, in.chunk_length, order, shuffle_rng)) {
      const int64_t len = static_cast<int64_t>(minibatch.rows.size());
      // Each rank takes its shard of the minibatch; the shards' losses are scaled to their share
      // of the minibatch's mean, so their gradients sum to the whole minibatch's.
      const Shard shard = parallel ? ShardOf(len, data_parallel->rank(), data_parallel->ranks()) : Shard{0, len};
      const double share = static_cast<double>(shard.end - shard.begin) / static_cast<double>(len);
      const auto idx = torch::from_blob(const_cast<int64_t*>(minibatch.rows.data()) + shard.begin,
                                        {shard.end - shard.begin}, torch::kInt64);
      const std::optional<MinibatchTerms> step =
          StepMinibatch(MinibatchLossOf(in, minibatch, idx, critic_only), parallel ? share : 0.0, params, reduced);
      if (step) {
        clip_sum += step->clip_fraction;
        kl_sum += step->kl;
        policy_sum += step->surrogate;
        value_sum += step->value;
        entropy_sum += step->entropy;
        ++minibatches;
      } else {
        ++stats->skipped_minibatches;
      }
      if (single) break;
    }
  }
  stats->kl = kl_sum;
  stats->policy_loss = policy_sum;
  stats->value_loss = value_sum;
  stats->entropy = entropy_sum;
  stats->clip_fraction = clip_sum;
  return minibatches;
}

UpdateStats PpoLearner::Update(const TrajectoryBatch& batch, uint64_t agent_steps) {
  Impl& m = *impl_;
  CheckBatchFitsScenario(m.spec, m.ppo.critic_sees_anomaly(), batch);
  const int64_t n = batch.steps();
  UpdateStats stats;
  stats.samples = n;
  // Recorded below, once the state to undo to is saved, so an update that fails undoes it.
  const bool lr_drops_now =
      !m.lr_dropped_at && TeamBeatsStoppingAtOnce(m.ppo, StopAtOnceRisk(m.spec), batch.reward, batch.last);
  stats.lr = ScheduledLr(m.ppo, agent_steps) * (m.lr_dropped_at || lr_drops_now ? m.ppo.lr_drop_fraction() : 1.0);
  for (auto& group : m.optimizer->param_groups()) {
    static_cast<torch::optim::AdamOptions&>(group.options()).lr(stats.lr);
  }
  CriticInput critic_in = MakeCriticInput(m.spec, m.ppo, batch);
  const Impl::UpdateInputs in = m.MakeUpdateInputs(batch, critic_in.rows, critic_in.width, &stats.explained_variance);

  const Impl::Saved before = m.Save();
  if (lr_drops_now) m.lr_dropped_at = m.version;
  const bool critic_only = m.critic_only_updates > 0;
  if (critic_only) --m.critic_only_updates;
  int64_t minibatches = 0;
  try {
    minibatches = m.RunEpochs(in, n, critic_only, &stats);
  } catch (const DataParallelError&) {  // another rank is gone: leave this one as it was
    m.Restore(before);
    throw;
  }
  auto fail = [&](const std::string& why) {
    m.Restore(before);
    throw UpdateError("PpoLearner::Update: " + why + "; the update was undone");
  };
  if (minibatches == 0) fail("every minibatch had a non-finite loss or gradient");
  stats.kl /= minibatches;
  stats.policy_loss /= minibatches;
  stats.value_loss /= minibatches;
  stats.entropy /= minibatches;
  stats.clip_fraction /= minibatches;
  if (!std::isfinite(stats.kl) || !std::isfinite(stats.policy_loss) || !std::isfinite(stats.value_loss) ||
      !m.ParametersFinite()) {
    fail("the loss or the parameters became non-finite (kl " + std::to_string(stats.kl) + ", value loss " +
         std::to_string(stats.value_loss) + ")");
  }
  if (!critic_only) m.kl_coeff = AdaptKlCoeff(m.kl_coeff, stats.kl, m.ppo);
  stats.kl_coeff = m.kl_coeff;
  ++m.version;
  return stats;
}

void PpoLearner::SetDataParallel(DataParallelGroup* group) {
  if (group != nullptr && group->ranks() > 1 && impl_->actor->recurrent()) {
    throw std::invalid_argument(
        "learner ranks: a RECURRENT_EQUIVARIANT actor is trained by one learner rank (its minibatches are "
        "whole chunks, which the ranks do not yet share out)");
  }
  impl_->data_parallel = group;
  if (group == nullptr || group->ranks() < 2) return;
  std::string state;
  if (group->rank() == 0) {
    Checkpoint checkpoint;
    SaveState(checkpoint);
    state = checkpoint.SerializeAsString();
  }
  group->Broadcast(state, "rank 0's parameters and optimiser state");
  // The minibatches are drawn from the seed: every rank must shuffle as rank 0 does.
  std::string seed = std::to_string(impl_->seed);
  group->Broadcast(seed, "rank 0's seed");
  if (group->rank() == 0) return;
  Checkpoint checkpoint;
  if (!checkpoint.ParseFromString(state)) throw DataParallelError("learner ranks: rank 0's state does not parse");
  LoadState(checkpoint);
  impl_->seed = std::stoull(seed);
}

uint64_t PpoLearner::ParameterHash() const {
  uint64_t hash = 1469598103934665603ull;  // FNV-1a over the bytes of every parameter
  for (const auto& p : impl_->Parameters()) {
    const auto c = p.detach().contiguous();
    const auto* bytes = reinterpret_cast<const unsigned char*>(c.data_ptr<float>());
    for (int64_t i = 0; i < c.numel() * static_cast<int64_t>(sizeof(float)); ++i) {
      hash = (hash ^ bytes[i]) * 1099511628211ull;
    }
  }
  return hash;
}

void PpoLearner::SaveState(Checkpoint& c) const {
  c.set_actor_module(SaveToBytes([&](std::ostream& out) { torch::save(impl_->actor, out); }));
  c.set_critic_module(SaveToBytes([&](std::ostream& out) { torch::save(impl_->critic, out); }));
  c.set_optimizer(SaveToBytes([&](std::ostream& out) { torch::save(*impl_->optimizer, out); }));
  c.set_kl_coeff(impl_->kl_coeff);
  c.set_policy_version(impl_->version);
  if (impl_->lr_dropped_at) {
    c.set_lr_dropped_at_version(*impl_->lr_dropped_at);
  } else {
    c.clear_lr_dropped_at_version();
  }
  *c.mutable_actor() = ExportActor();
}

void PpoLearner::LoadState(const Checkpoint& c) {
  try {
    std::istringstream actor(c.actor_module()), critic(c.critic_module()), optimizer(c.optimizer());
    torch::load(impl_->actor, actor);
    torch::load(impl_->critic, critic);
    torch::load(*impl_->optimizer, optimizer);
  } catch (const c10::Error& e) {
    throw std::runtime_error(std::string("checkpoint does not fit this learner: ") + e.what_without_backtrace());
  }
  impl_->kl_coeff = c.kl_coeff();
  impl_->version = c.policy_version();
  impl_->lr_dropped_at =
      c.has_lr_dropped_at_version() ? std::optional<uint64_t>(c.lr_dropped_at_version()) : std::nullopt;
}

}  // namespace marla
