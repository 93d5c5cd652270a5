// The Eigen actor (policies/actor.h): a row's logits and memory do not depend on the batch.
#include "policies/actor.h"

#include <gtest/gtest.h>

#include <string>
#include <vector>

#include "env/rng.h"
#include "tests/random_actor.h"
#include "tests/test_util.h"

namespace marla {
namespace {

using marla::testing::SpecFromText;

// An agent acting alone (marla-agent) must compute, bit for bit, what the simulator's batch
// computes, through every head: the stop head (ARGMAX_POSTERIOR) and the message head
// (LEARNED_SYMBOLS with symbols no process kind takes), over steps of the recurrent state.
TEST(ActorTest, EachRowComputesTheSameLogitsAndMemoryAloneAsInABatch) {
  for (const std::string& env : {std::string("num_processes: 6 messages: LAST_ACTION declaration: ARGMAX_POSTERIOR"),
                                 std::string("num_processes: 6 messages: LEARNED_SYMBOLS symbol_bits: 5 "
                                             "own_last_sample: true declaration: LEARNED")}) {
    const EnvSpec spec = SpecFromText(env);
    const ActorNetwork net =
        ActorNetwork::FromProto(testing::RandomRecurrentActor(spec, /*seed=*/17, /*scale=*/3.0, /*stop_bias=*/-3.0f));
    constexpr int kRows = 9;
    const int width = net.observation_size(), memory = net.memory_size();
    std::vector<float> batch_memory(static_cast<size_t>(kRows) * memory, 0.0f), alone_memory = batch_memory;
    Rng rng(3);
    ActorNetwork::RowMatrix batch_logits, alone_logits;
    for (int step = 0; step < 5; ++step) {
      std::vector<float> obs(static_cast<size_t>(kRows) * width);
      for (float& x : obs) x = static_cast<float>(rng.Uniform());
      net.Logits(obs.data(), kRows, batch_logits, batch_memory.data());
      for (int r = 0; r < kRows; ++r) {
        net.Logits(obs.data() + static_cast<size_t>(r) * width, 1, alone_logits,
                   alone_memory.data() + static_cast<size_t>(r) * memory);
        for (int a = 0; a < net.num_actions(); ++a) {
          ASSERT_EQ(alone_logits(0, a), batch_logits(r, a))
              << env << ": step " << step << " row " << r << " action " << a;
        }
      }
      ASSERT_EQ(alone_memory, batch_memory) << env << ": step " << step;
    }
  }
}

}  // namespace
}  // namespace marla
