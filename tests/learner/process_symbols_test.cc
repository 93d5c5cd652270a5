// ppo.symbols_name_processes: under LEARNED_SYMBOLS with 2^B > M, the equivariant actor's
// symbols r M + i are about process i, as a sender chooses them and as a receiver reads them.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <numeric>
#include <random>
#include <string>
#include <vector>

#include "env/config.h"
#include "learner/ppo_learner.h"
#include "policies/actor.h"
#include "tests/test_util.h"

namespace marla {
namespace {

using marla::testing::SpecFromText;

ActorWeights UntrainedActor(const EnvSpec& spec, bool name_processes, ActorKind kind = PERMUTATION_EQUIVARIANT) {
  PpoConfig ppo;
  ppo.set_actor(kind);
  ppo.set_orthogonal_init(false);  // LibTorch's default init: large weights, logits that differ
  ppo.set_symbols_name_processes(name_processes);
  PpoLearner learner(spec, ValidatedPpoConfig(ppo), 9);
  return learner.ExportActor();
}

TEST(ProcessSymbolsTest, TheKindsAreTheWholeMultiplesOfTheProcessesBelowTheAlphabet) {
  EXPECT_EQ(MessageProcessKinds(1, 10), 0);
  EXPECT_EQ(MessageProcessKinds(8, 10), 0);
  EXPECT_EQ(MessageProcessKinds(16, 10), 1);
  EXPECT_EQ(MessageProcessKinds(32, 10), 3);
  EXPECT_EQ(MessageProcessKinds(256, 10), 25);
  EXPECT_EQ(MessageProcessKinds(16, 5), 3);  // 15 about a process, 1 about none
  for (const bool name : {true, false}) {
    const ActorWeights w =
        UntrainedActor(SpecFromText("num_processes: 4 messages: LEARNED_SYMBOLS symbol_bits: 4"), name);
    EXPECT_EQ(w.message_process_kinds(), name ? 3 : 0);
    EXPECT_EQ(w.message_head().outputs(), name ? 4 : 16);
  }
  // 2^B <= M: nothing to name, the same actor either way.
  const EnvSpec small = SpecFromText("num_processes: 10 messages: LEARNED_SYMBOLS symbol_bits: 3");
  EXPECT_FALSE(UntrainedActor(small, true).has_message_process_kinds());
  EXPECT_EQ(UntrainedActor(small, true).SerializeAsString().size(),
            UntrainedActor(small, false).SerializeAsString().size());
}

// Relabelling the processes (the posterior, and every received symbol r M + i to r M + perm[i])
// relabels the sampling and declaration logits and the chosen symbols r M + i alike, and leaves
// the stop logit and the symbols about no process alone. With symbols_name_processes false the
// received symbols are not relabelled and the chosen ones keep their logits.
TEST(ProcessSymbolsTest, ASymbolAboutAProcessMovesWithItWhenTheProcessesAreRelabelled) {
  for (const char* env : {"num_processes: 4 num_agents: 3 messages: LEARNED_SYMBOLS symbol_bits: 4",
                          "num_processes: 3 declaration: LEARNED messages: LEARNED_SYMBOLS symbol_bits: 3",
                          "num_processes: 4 num_agents: 3 messages: LEARNED_SYMBOLS symbol_bits: 4 "
                          "peer_sample_counts: true own_last_sample: true"})
    for (const bool name : {true, false})
      for (const ActorKind kind : {PERMUTATION_EQUIVARIANT, RECURRENT_EQUIVARIANT}) {
        SCOPED_TRACE(std::string(env) + (name ? " naming" : " not naming") + " " + ActorKind_Name(kind));
        const EnvSpec spec = SpecFromText(env);
        const ActorNetwork net = ActorNetwork::FromProto(UntrainedActor(spec, name, kind));
        const int m = spec.num_processes, o = spec.observation_size(), s = spec.learned_symbols(),
                  base = spec.base_actions(), peers = spec.num_agents - 1, pw = spec.observation_width_per_peer();
        const int addressed = name ? MessageProcessKinds(s, m) * m : 0;
        ASSERT_GT(MessageProcessKinds(s, m), 0);
        std::mt19937 rng(4);
        std::uniform_real_distribution<float> unit(0.0f, 1.0f);
        std::vector<int> perm(m);
        std::iota(perm.begin(), perm.end(), 0);
        auto moved_symbol = [&](int symbol) {
          return symbol < addressed ? symbol - symbol % m + perm[symbol % m] : symbol;
        };
        auto moved_base = [&](int a) { return a < m ? perm[a] : a < 2 * m && base == 2 * m ? m + perm[a - m] : a; };
        double largest_symbol_effect = 0;
        for (int trial = 0; trial < 20; ++trial) {
          std::vector<float> obs(o, 0.0f), moved(o, 0.0f);
          float sum = 0;
          for (int i = 0; i < m; ++i) sum += obs[i] = unit(rng) * unit(rng);
          for (int i = 0; i < m; ++i) obs[i] /= sum;
          std::vector<int> received(peers);
          for (int j = 0; j < peers; ++j) received[j] = static_cast<int>(unit(rng) * s) % s;
          std::shuffle(perm.begin(), perm.end(), rng);
          for (int i = 0; i < m; ++i) moved[perm[i]] = obs[i];
          if (spec.own_last_sample) {  // the agent's last sample, of process `last`, moves with it
            const int last = static_cast<int>(unit(rng) * m) % m;
            const float ratio = 4.0f * unit(rng) - 2.0f;
            obs[o - 2 * m + last] = moved[o - 2 * m + perm[last]] = 1.0f;
            obs[o - m + last] = moved[o - m + perm[last]] = ratio;
          }
          for (int j = 0; j < peers; ++j) {
            obs[m + j * pw + received[j]] = 1.0f;
            moved[m + j * pw + moved_symbol(received[j])] = 1.0f;
            if (!spec.peer_sample_counts) continue;
            for (int t = 0; t < s; ++t) {  // each symbol's count moves with it too
              const float count = unit(rng) < 0.5f ? 0.0f : unit(rng);
              obs[m + j * pw + s + t] = count;
              moved[m + j * pw + s + moved_symbol(t)] = count;
            }
          }
          std::vector<float> memory(2 * static_cast<size_t>(net.memory_size()), 0.0f);
          ActorNetwork::RowMatrix before, after;
          net.Logits(obs.data(), 1, before, memory.data());
          net.Logits(moved.data(), 1, after, memory.data() + net.memory_size());
          for (int symbol = 0; symbol < s; ++symbol)
            for (int a = 0; a < base; ++a) {
              ASSERT_NEAR(after(0, moved_symbol(symbol) * base + moved_base(a)), before(0, symbol * base + a), 1e-4)
                  << "symbol " << symbol << " action " << a;
            }
          // The symbol a peer sent changes what the receiver does.
          if (addressed > 0) {
            std::vector<float> other = obs;
            other[m + received[0]] = 0.0f;
            other[m + (received[0] + 1) % s] = 1.0f;
            std::fill(memory.begin(), memory.end(), 0.0f);
            ActorNetwork::RowMatrix changed;
            net.Logits(other.data(), 1, changed, memory.data());
            for (int i = 0; i < net.num_actions(); ++i)
              largest_symbol_effect = std::max<double>(largest_symbol_effect, std::abs(changed(0, i) - before(0, i)));
          }
          // So does a count: of a symbol about a process, and of one about none.
          if (addressed > 0 && spec.peer_sample_counts) {
            for (const int t : {received[0], s - 1}) {
              std::vector<float> other = obs;
              other[m + s + t] += 0.5f;
              std::fill(memory.begin(), memory.end(), 0.0f);
              ActorNetwork::RowMatrix changed;
              net.Logits(other.data(), 1, changed, memory.data());
              double effect = 0;
              for (int i = 0; i < net.num_actions(); ++i)
                effect = std::max<double>(effect, std::abs(changed(0, i) - before(0, i)));
              EXPECT_GT(effect, 1e-4) << "the count of symbol " << t << " changed no logit";
            }
          }
        }
        if (addressed > 0) {
          EXPECT_GT(largest_symbol_effect, 1e-3) << "the received symbol changed no logit";
        }
      }
}

// An actor exported before message_process_kinds existed (the field unset) reads every symbol
// as a global feature; a message that claims another number of kinds is refused.
TEST(ProcessSymbolsTest, BadKindsAreRefusedNamingTheField) {
  const EnvSpec spec = SpecFromText("num_processes: 4 messages: LEARNED_SYMBOLS symbol_bits: 4");
  const ActorWeights good = UntrainedActor(spec, true);
  EXPECT_NO_THROW(ActorNetwork::FromProto(good));
  for (const int kinds : {-1, 4, 2}) {
    ActorWeights bad = good;
    bad.set_message_process_kinds(kinds);
    try {
      ActorNetwork::FromProto(bad);
      ADD_FAILURE() << "message_process_kinds " << kinds << " was accepted";
    } catch (const WeightsError& e) {
      const std::string what = e.what();
      EXPECT_NE(what.find("message_process_kinds " + std::to_string(kinds) + ", expected 0 or 3"), std::string::npos)
          << what;
    }
  }
  ActorWeights mlp = UntrainedActor(spec, true, MLP);
  EXPECT_FALSE(mlp.has_message_process_kinds());
  mlp.set_message_process_kinds(1);
  EXPECT_THROW(ActorNetwork::FromProto(mlp), WeightsError);
}

}  // namespace
}  // namespace marla
