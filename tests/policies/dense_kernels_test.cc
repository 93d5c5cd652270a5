#include "policies/dense_kernels.h"

#include <gtest/gtest.h>

#include <cmath>
#include <random>
#include <vector>

namespace marla {
namespace {

// Restores the process's kernel level when a test that changed it ends.
class DenseKernelsTest : public testing::Test {
 protected:
  void TearDown() override { UseKernelLevel(SupportedKernelLevel()); }

  static std::vector<float> Random(size_t n, std::mt19937& rng, float scale = 1.0f) {
    std::normal_distribution<float> normal(0.0f, scale);
    std::vector<float> out(n);
    for (float& v : out) v = normal(rng);
    return out;
  }
};

std::vector<KernelLevel> SupportedLevels() {
  std::vector<KernelLevel> levels;
  for (int l = 0; l <= static_cast<int>(SupportedKernelLevel()); ++l) levels.push_back(static_cast<KernelLevel>(l));
  return levels;
}

TEST_F(DenseKernelsTest, EveryVersionComputesTheLayerInDoublePrecisionsTerms) {
  std::mt19937 rng(3);
  for (const int outputs : {1, 2, 3, 11, 16, 20, 32, 64}) {
    for (const int inputs : {1, 7, 32, 64}) {
      for (const bool tanh : {false, true}) {
        const int64_t rows = 23, group = 10;  // not a multiple of any row block; groups of 10 rows
        const auto in = Random(rows * inputs, rng), weight_t = Random(static_cast<size_t>(inputs) * outputs, rng, 0.3f);
        const auto add = Random(3 * outputs, rng);
        for (const KernelLevel level : SupportedLevels()) {
          UseKernelLevel(level);
          ASSERT_EQ(ActiveKernelLevel(), level);
          std::vector<float> out(rows * outputs, NAN);
          AffineRows(in.data(), rows, inputs, weight_t.data(), outputs, add.data(), group, tanh, out.data());
          for (int64_t r = 0; r < rows; ++r) {
            for (int o = 0; o < outputs; ++o) {
              double expected = add[(r / group) * outputs + o];
              for (int i = 0; i < inputs; ++i) expected += double(in[r * inputs + i]) * weight_t[i * outputs + o];
              if (tanh) expected = std::tanh(expected);
              ASSERT_NEAR(out[r * outputs + o], expected, 2e-5 * (1.0 + std::abs(expected)))
                  << KernelLevelName(level) << " outputs " << outputs << " inputs " << inputs << " row " << r;
            }
          }
        }
      }
    }
  }
}

TEST_F(DenseKernelsTest, ARowIsTheSameWhateverElseIsInTheBatch) {
  // An agent acting alone (marla-agent) must compute what the simulator's batch computes.
  std::mt19937 rng(5);
  for (const int outputs : {1, 2, 3, 8, 11, 24, 32}) {
    for (const int inputs : {7, 24, 32}) {
      const int64_t rows = 37;
      const auto in = Random(rows * inputs, rng), weight_t = Random(static_cast<size_t>(inputs) * outputs, rng, 0.3f);
      const auto bias = Random(outputs, rng);
      std::vector<float> batch(rows * outputs), alone(outputs);
      AffineRows(in.data(), rows, inputs, weight_t.data(), outputs, bias.data(), rows, true, batch.data());
      for (int64_t r = 0; r < rows; ++r) {
        AffineRows(in.data() + r * inputs, 1, inputs, weight_t.data(), outputs, bias.data(), 1, true, alone.data());
        for (int o = 0; o < outputs; ++o) {
          ASSERT_EQ(alone[o], batch[r * outputs + o])
              << "outputs " << outputs << " inputs " << inputs << " row " << r << " output " << o;
        }
      }
      // A per-sample term added to each group of 6 rows (the equivariant actor's processes): a
      // sample's rows alone, with its own term, as in the batch.
      const int64_t group = 6, samples = 6;
      const auto add = Random(samples * outputs, rng);
      std::vector<float> grouped(group * samples * outputs), one(group * outputs);
      AffineRows(in.data(), group * samples, inputs, weight_t.data(), outputs, add.data(), group, false,
                 grouped.data());
      for (int64_t b = 0; b < samples; ++b) {
        AffineRows(in.data() + b * group * inputs, group, inputs, weight_t.data(), outputs, add.data() + b * outputs,
                   group, false, one.data());
        for (int64_t o = 0; o < group * outputs; ++o) {
          ASSERT_EQ(one[o], grouped[b * group * outputs + o])
              << "grouped: outputs " << outputs << " inputs " << inputs << " sample " << b << " value " << o;
        }
      }
    }
  }
}

TEST_F(DenseKernelsTest, TanhIsWithinAMillionthOfTheLibrarys) {
  double worst = 0.0;
  for (int k = -200000; k <= 200000; ++k) {
    const float x = static_cast<float>(k) * 1e-4f;
    worst = std::max(worst, std::abs(double(FastTanh(x)) - std::tanh(double(x))));
  }
  EXPECT_LT(worst, 1e-6);
  EXPECT_EQ(FastTanh(1e-5f), 1e-5f);
  EXPECT_EQ(FastTanh(1e30f), FastTanh(8.0f));
  EXPECT_LE(FastTanh(1e30f), 1.0f);
  EXPECT_GE(FastTanh(-1e30f), -1.0f);
}

TEST_F(DenseKernelsTest, PoolingGivesTheMeanAndMaxOfEachBlock) {
  std::mt19937 rng(7);
  const int groups = 5, group = 10;
  for (const int width : {3, 32}) {
    const auto h = Random(static_cast<size_t>(groups) * group * width, rng);
    for (const KernelLevel level : SupportedLevels()) {
      UseKernelLevel(level);
      std::vector<float> out(2 * groups * width, NAN);
      MeanMaxPool(h.data(), groups, group, width, out.data());
      for (int b = 0; b < groups; ++b) {
        for (int j = 0; j < width; ++j) {
          double sum = 0.0;
          float top = -INFINITY;
          for (int k = 0; k < group; ++k) {
            sum += h[(b * group + k) * width + j];
            top = std::max(top, h[(b * group + k) * width + j]);
          }
          EXPECT_NEAR(out[b * 2 * width + j], sum / group, 1e-6) << KernelLevelName(level);
          EXPECT_EQ(out[b * 2 * width + width + j], top) << KernelLevelName(level);
        }
      }
    }
  }
}

TEST_F(DenseKernelsTest, ALevelAboveTheCpusIsCappedAtTheCpus) {
  UseKernelLevel(KernelLevel::kAvx512);
  EXPECT_LE(static_cast<int>(ActiveKernelLevel()), static_cast<int>(SupportedKernelLevel()));
  UseKernelLevel(KernelLevel::kBaseline);
  EXPECT_EQ(ActiveKernelLevel(), KernelLevel::kBaseline);
}

}  // namespace
}  // namespace marla
