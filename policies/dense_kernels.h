// The inner loops of the Eigen actor's forward pass (policies/actor.h): a dense layer over many
// rows, the pooling of the permutation-equivariant actor and the GRU cell of the recurrent one. Each is compiled three
// times, for AVX-512, for AVX2 with FMA and for baseline x86-64, and the loader picks the one the CPU runs (GCC and
// Clang target_clones), so one binary is fast on a new machine and still runs on an old one. On other architectures
// there is one plain version.
//
// A row's result does not depend on how many rows are computed at once or where the row sits in
// the batch (the sum over inputs runs in one order), so an agent that acts alone (marla-agent)
// computes what the simulator's batch computes on the same CPU. The versions for different CPUs
// may differ in the last bits (FMA rounds once): the learner's log-probability check allows for
// it (batch_check/trajectory_check.h, kLogProbTolerance).
#ifndef MARLA_POLICIES_DENSE_KERNELS_H_
#define MARLA_POLICIES_DENSE_KERNELS_H_

#include <cstdint>

namespace marla {

// out[r][o] = add[r / group][o] + sum_i in[r][i] weight_t[i][o], for r < rows, o < outputs;
// then tanh of every value when `tanh`. `in` is rows x inputs, `weight_t` inputs x outputs
// (the transpose of a layer's outputs x inputs weight), `add` ceil(rows / group) x outputs (the
// bias: group = rows; a per-sample context term: group = the rows of a sample), `out` rows x
// outputs, all row-major and contiguous; `out` aliases none of the others.
void AffineRows(const float* in, int64_t rows, int inputs, const float* weight_t, int outputs, const float* add,
                int64_t group, bool tanh, float* out);

// For each of `groups` blocks of `group` rows of h (rows of `width`), the row
// [mean of the block, max of the block] (2 width floats) in out.
void MeanMaxPool(const float* h, int64_t groups, int group, int width, float* out);

// The recurrent actor's GRU cell on `rows` rows of `units` units: gates_input and gates_hidden
// are rows x 3 units (reset, update, new), `state` rows x units is replaced by
// h' = n + z (h - n), r = σ(Ir + Hr), z = σ(Iz + Hz), n = tanh(In + r Hn), also written to `out`
// (rows x units, not aliasing `state`). σ(x) = (1 + tanh(x / 2)) / 2 with FastTanh. With
// `gates_out` (rows x 3 units), also r, z and n there, for the learner's backward pass.
void GruStep(const float* gates_input, const float* gates_hidden, int64_t rows, int units, float* state, float* out,
             float* gates_out = nullptr);

// The instruction sets a version is compiled for, in increasing order.
enum class KernelLevel { kBaseline = 0, kAvx2 = 1, kAvx512 = 2 };
// The best version this CPU runs: the one AffineRows and MeanMaxPool use unless told otherwise.
KernelLevel SupportedKernelLevel();
const char* KernelLevelName(KernelLevel level);
// Makes AffineRows and MeanMaxPool use `level` (at most the supported one) in the whole
// process: for benchmarks that measure one version against another in one run, and tests.
void UseKernelLevel(KernelLevel level);
KernelLevel ActiveKernelLevel();

// The tanh AffineRows applies: Eigen's rational approximation (its generic_fast_tanh_float),
// within 1e-6 of std::tanh.
float FastTanh(float x);

}  // namespace marla

#endif  // MARLA_POLICIES_DENSE_KERNELS_H_
