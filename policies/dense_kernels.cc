#include "policies/dense_kernels.h"

#include <algorithm>
#include <atomic>
#include <cmath>

namespace marla {
namespace {

#define MARLA_INLINE inline __attribute__((always_inline))

// Eigen's generic_fast_tanh_float: a 13/6 rational approximation on [-c, c], x itself near 0.
// The clamp is the one Eigen uses without FMA, so no version rounds past +-1.
MARLA_INLINE float TanhBody(float a) {
  constexpr float kClamp = 7.90531110763549805f;
  const float x = std::min(std::max(a, -kClamp), kClamp);
  const float x2 = x * x;
  float p = x2 * -2.76076847742355e-16f + 2.00018790482477e-13f;
  p = x2 * p + -8.60467152213735e-11f;
  p = x2 * p + 5.12229709037114e-08f;
  p = x2 * p + 1.48572235717979e-05f;
  p = x2 * p + 6.37261928875436e-04f;
  p = x2 * p + 4.89352455891786e-03f;
  p = x * p;
  float q = x2 * 1.19825839466702e-06f + 1.18534705686654e-04f;
  q = x2 * q + 2.26843463243900e-03f;
  q = x2 * q + 4.89352518554385e-03f;
  const float ratio = p / q;
  return std::abs(a) < 0.0004f ? x : ratio;
}

// kRows rows starting at `row`, kWidth outputs known at compile time: the accumulators stay in
// registers and each weight row is loaded once for kRows rows. Every row's sum runs over the
// inputs in order, whatever kRows is.
template <int kWidth, int kRows>
MARLA_INLINE void FixedWidthRows(const float* __restrict in, int64_t row, int inputs, const float* __restrict weight_t,
                                 const float* __restrict add, int64_t group, bool tanh, float* __restrict out) {
  float acc[kRows][kWidth];
  for (int k = 0; k < kRows; ++k) {
    const float* a = add + ((row + k) / group) * kWidth;
    for (int j = 0; j < kWidth; ++j) acc[k][j] = a[j];
  }
  for (int i = 0; i < inputs; ++i) {
    const float* w = weight_t + static_cast<int64_t>(i) * kWidth;
    for (int k = 0; k < kRows; ++k) {
      const float x = in[(row + k) * inputs + i];
      for (int j = 0; j < kWidth; ++j) acc[k][j] += x * w[j];
    }
  }
  for (int k = 0; k < kRows; ++k) {
    float* o = out + (row + k) * kWidth;
    for (int j = 0; j < kWidth; ++j) o[j] = tanh ? TanhBody(acc[k][j]) : acc[k][j];
  }
}

// Rows per block: as many as keep the accumulators in kRegisters vector registers of kLanes
// floats, so each weight row loaded serves several rows and the sums of different rows hide each
// other's multiply-add latency. The per-process head (1 or 2 outputs) keeps scalar sums: 8 rows
// at a time.
template <int kWidth, int kLanes, int kRegisters>
constexpr int RowsPerBlock() {
  if (kWidth <= 2) return 8;
  const int registers_per_row = (kWidth + kLanes - 1) / kLanes;
  const int rows = kRegisters / registers_per_row;
  return rows < 1 ? 1 : (rows > 8 ? 8 : rows);
}

template <int kWidth, int kLanes, int kRegisters>
MARLA_INLINE void FixedWidth(const float* __restrict in, int64_t rows, int inputs, const float* __restrict weight_t,
                             const float* __restrict add, int64_t group, bool tanh, float* __restrict out) {
  constexpr int kBlock = RowsPerBlock<kWidth, kLanes, kRegisters>();
  int64_t r = 0;
  for (; r + kBlock <= rows; r += kBlock) {
    FixedWidthRows<kWidth, kBlock>(in, r, inputs, weight_t, add, group, tanh, out);
  }
  for (; r < rows; ++r) FixedWidthRows<kWidth, 1>(in, r, inputs, weight_t, add, group, tanh, out);
}

MARLA_INLINE void AnyWidth(const float* __restrict in, int64_t rows, int inputs, const float* __restrict weight_t,
                           int outputs, const float* __restrict add, int64_t group, bool tanh, float* __restrict out) {
  for (int64_t r = 0; r < rows; ++r) {
    float* __restrict o = out + r * outputs;
    const float* a = add + (r / group) * outputs;
    for (int j = 0; j < outputs; ++j) o[j] = a[j];
    for (int i = 0; i < inputs; ++i) {
      const float x = in[r * inputs + i];
      const float* w = weight_t + static_cast<int64_t>(i) * outputs;
      for (int j = 0; j < outputs; ++j) o[j] += x * w[j];
    }
    if (tanh) {
      for (int j = 0; j < outputs; ++j) o[j] = TanhBody(o[j]);
    }
  }
}

template <int kLanes, int kRegisters>
MARLA_INLINE void AffineRowsBody(const float* in, int64_t rows, int inputs, const float* weight_t, int outputs,
                                 const float* add, int64_t group, bool tanh, float* out) {
  group = std::max<int64_t>(group, 1);
  switch (outputs) {
    case 1:
      return FixedWidth<1, kLanes, kRegisters>(in, rows, inputs, weight_t, add, group, tanh, out);
    case 2:
      return FixedWidth<2, kLanes, kRegisters>(in, rows, inputs, weight_t, add, group, tanh, out);
    case 32:
      return FixedWidth<32, kLanes, kRegisters>(in, rows, inputs, weight_t, add, group, tanh, out);
    case 64:
      return FixedWidth<64, kLanes, kRegisters>(in, rows, inputs, weight_t, add, group, tanh, out);
    case 96:  // the recurrent actor's gates at 32 units
      return FixedWidth<96, kLanes, kRegisters>(in, rows, inputs, weight_t, add, group, tanh, out);
    default:
      return AnyWidth(in, rows, inputs, weight_t, outputs, add, group, tanh, out);
  }
}

// kWidth > 0: the width known at compile time (the block's sums stay in registers).
template <int kWidth>
MARLA_INLINE void MeanMaxPoolWidth(const float* __restrict h, int64_t groups, int group, int width_rt,
                                   float* __restrict out) {
  const int width = kWidth > 0 ? kWidth : width_rt;
  const float inverse = 1.0f / static_cast<float>(group);
  for (int64_t b = 0; b < groups; ++b) {
    const float* block = h + b * group * width;
    float* __restrict mean = out + b * 2 * width;
    float* __restrict top = mean + width;
    for (int j = 0; j < width; ++j) mean[j] = top[j] = block[j];
    for (int k = 1; k < group; ++k) {
      const float* row = block + static_cast<int64_t>(k) * width;
      for (int j = 0; j < width; ++j) {
        mean[j] += row[j];
        top[j] = std::max(top[j], row[j]);
      }
    }
    for (int j = 0; j < width; ++j) mean[j] *= inverse;
  }
}

MARLA_INLINE void MeanMaxPoolBody(const float* h, int64_t groups, int group, int width, float* out) {
  switch (width) {
    case 16:
      return MeanMaxPoolWidth<16>(h, groups, group, width, out);
    case 32:
      return MeanMaxPoolWidth<32>(h, groups, group, width, out);
    case 64:
      return MeanMaxPoolWidth<64>(h, groups, group, width, out);
    default:
      return MeanMaxPoolWidth<0>(h, groups, group, width, out);
  }
}

using AffineRowsFn = void (*)(const float*, int64_t, int, const float*, int, const float*, int64_t, bool, float*);
using MeanMaxPoolFn = void (*)(const float*, int64_t, int, int, float*);
using GruStepFn = void (*)(const float*, const float*, int64_t, int, float*, float*, float*);

// σ(x) = (1 + tanh(x / 2)) / 2, with the tanh the layers use. kUnits > 0: the width known at
// compile time, so the loop over the units vectorises.
template <int kUnits>
MARLA_INLINE void GruStepWidth(const float* gates_input, const float* gates_hidden, int64_t rows, int units_rt,
                               float* state, float* out, float* gates_out) {
  const int units = kUnits > 0 ? kUnits : units_rt;
  const int64_t gates = 3 * static_cast<int64_t>(units);
  for (int64_t r = 0; r < rows; ++r) {
    const float* __restrict gi = gates_input + r * gates;
    const float* __restrict gh = gates_hidden + r * gates;
    float* __restrict h = state + r * units;
    float* __restrict o = out + r * units;
    float reset[kUnits > 0 ? kUnits : 1024], update[kUnits > 0 ? kUnits : 1024];
    for (int u0 = 0; u0 < units; u0 += 1024) {  // blocks of at most 1024 units (kMaxLayerWidth / 8)
      const int n = std::min(units - u0, 1024);
      for (int u = 0; u < n; ++u) {
        reset[u] = 0.5f + 0.5f * TanhBody(0.5f * (gi[u0 + u] + gh[u0 + u]));
        update[u] = 0.5f + 0.5f * TanhBody(0.5f * (gi[units + u0 + u] + gh[units + u0 + u]));
      }
      for (int u = 0; u < n; ++u) {
        const float candidate = TanhBody(gi[2 * units + u0 + u] + reset[u] * gh[2 * units + u0 + u]);
        const float next = candidate + update[u] * (h[u0 + u] - candidate);
        if (gates_out != nullptr) {
          float* g = gates_out + r * gates + u0 + u;
          g[0] = reset[u];
          g[units] = update[u];
          g[2 * units] = candidate;
        }
        h[u0 + u] = next;
        o[u0 + u] = next;
      }
    }
  }
}

MARLA_INLINE void GruStepBody(const float* gates_input, const float* gates_hidden, int64_t rows, int units,
                              float* state, float* out, float* gates_out) {
  switch (units) {
    case 32:
      return GruStepWidth<32>(gates_input, gates_hidden, rows, units, state, out, gates_out);
    case 64:
      return GruStepWidth<64>(gates_input, gates_hidden, rows, units, state, out, gates_out);
    default:
      return GruStepWidth<0>(gates_input, gates_hidden, rows, units, state, out, gates_out);
  }
}

struct Kernels {
  AffineRowsFn affine_rows;
  MeanMaxPoolFn mean_max_pool;
  GruStepFn gru_step;
};

// The accumulator registers of each version: half of AVX-512's 32 and of AVX2's 16; baseline
// x86-64 (SSE2, 16 registers) is fastest with 2 rows of width 32 at a time although they spill
// (ppo_bench BM_CheckBatch).
void AffineRowsBaseline(const float* in, int64_t rows, int inputs, const float* weight_t, int outputs, const float* add,
                        int64_t group, bool tanh, float* out) {
  AffineRowsBody<4, 16>(in, rows, inputs, weight_t, outputs, add, group, tanh, out);
}
void MeanMaxPoolBaseline(const float* h, int64_t groups, int group, int width, float* out) {
  MeanMaxPoolBody(h, groups, group, width, out);
}
void GruStepBaseline(const float* gi, const float* gh, int64_t rows, int units, float* state, float* out,
                     float* gates_out) {
  GruStepBody(gi, gh, rows, units, state, out, gates_out);
}

#if defined(__x86_64__) && (defined(__GNUC__) || defined(__clang__))
#define MARLA_AVX512 __attribute__((target("avx512f,avx512vl,avx512bw,avx512dq,avx2,fma")))
#define MARLA_AVX2 __attribute__((target("avx2,fma")))
MARLA_AVX512 void AffineRowsAvx512(const float* in, int64_t rows, int inputs, const float* weight_t, int outputs,
                                   const float* add, int64_t group, bool tanh, float* out) {
  AffineRowsBody<16, 16>(in, rows, inputs, weight_t, outputs, add, group, tanh, out);
}
MARLA_AVX512 void MeanMaxPoolAvx512(const float* h, int64_t groups, int group, int width, float* out) {
  MeanMaxPoolBody(h, groups, group, width, out);
}
MARLA_AVX512 void GruStepAvx512(const float* gi, const float* gh, int64_t rows, int units, float* state, float* out,
                                float* gates_out) {
  GruStepBody(gi, gh, rows, units, state, out, gates_out);
}
MARLA_AVX2 void AffineRowsAvx2(const float* in, int64_t rows, int inputs, const float* weight_t, int outputs,
                               const float* add, int64_t group, bool tanh, float* out) {
  AffineRowsBody<8, 8>(in, rows, inputs, weight_t, outputs, add, group, tanh, out);
}
MARLA_AVX2 void MeanMaxPoolAvx2(const float* h, int64_t groups, int group, int width, float* out) {
  MeanMaxPoolBody(h, groups, group, width, out);
}
MARLA_AVX2 void GruStepAvx2(const float* gi, const float* gh, int64_t rows, int units, float* state, float* out,
                            float* gates_out) {
  GruStepBody(gi, gh, rows, units, state, out, gates_out);
}
#undef MARLA_AVX512
#undef MARLA_AVX2

KernelLevel BestLevel() {
  __builtin_cpu_init();
  if (__builtin_cpu_supports("avx512f") && __builtin_cpu_supports("avx512vl") && __builtin_cpu_supports("avx512bw") &&
      __builtin_cpu_supports("avx512dq")) {
    return KernelLevel::kAvx512;
  }
  if (__builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma")) return KernelLevel::kAvx2;
  return KernelLevel::kBaseline;
}

Kernels KernelsAt(KernelLevel level) {
  switch (level) {
    case KernelLevel::kAvx512:
      return {AffineRowsAvx512, MeanMaxPoolAvx512, GruStepAvx512};
    case KernelLevel::kAvx2:
      return {AffineRowsAvx2, MeanMaxPoolAvx2, GruStepAvx2};
    case KernelLevel::kBaseline:
      break;
  }
  return {AffineRowsBaseline, MeanMaxPoolBaseline, GruStepBaseline};
}
#else
KernelLevel BestLevel() { return KernelLevel::kBaseline; }
Kernels KernelsAt(KernelLevel) { return {AffineRowsBaseline, MeanMaxPoolBaseline, GruStepBaseline}; }
#endif

std::atomic<KernelLevel>& ActiveLevel() {
  static std::atomic<KernelLevel> level{BestLevel()};
  return level;
}

Kernels Active() { return KernelsAt(ActiveLevel().load(std::memory_order_relaxed)); }

}  // namespace

KernelLevel SupportedKernelLevel() {
  static const KernelLevel level = BestLevel();
  return level;
}

void UseKernelLevel(KernelLevel level) { ActiveLevel().store(std::min(level, SupportedKernelLevel())); }

KernelLevel ActiveKernelLevel() { return ActiveLevel().load(); }

const char* KernelLevelName(KernelLevel level) {
  switch (level) {
    case KernelLevel::kAvx512:
      return "avx512";
    case KernelLevel::kAvx2:
      return "avx2";
    case KernelLevel::kBaseline:
      break;
  }
  return "baseline";
}

void AffineRows(const float* in, int64_t rows, int inputs, const float* weight_t, int outputs, const float* add,
                int64_t group, bool tanh, float* out) {
  Active().affine_rows(in, rows, inputs, weight_t, outputs, add, group, tanh, out);
}

void MeanMaxPool(const float* h, int64_t groups, int group, int width, float* out) {
  Active().mean_max_pool(h, groups, group, width, out);
}

void GruStep(const float* gates_input, const float* gates_hidden, int64_t rows, int units, float* state, float* out,
             float* gates_out) {
  Active().gru_step(gates_input, gates_hidden, rows, units, state, out, gates_out);
}

float FastTanh(float x) { return TanhBody(x); }

}  // namespace marla
