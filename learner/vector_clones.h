// MARLA_VECTOR_CLONES before a function compiles it for AVX-512 (x86-64-v4), AVX2 (x86-64-v3) and
// baseline x86-64, and the loader picks the one the CPU runs (GCC target_clones). For the few
// hot loops of the update that the compiler vectorises; elsewhere (other compilers, other
// architectures) it is nothing.
#ifndef MARLA_LEARNER_VECTOR_CLONES_H_
#define MARLA_LEARNER_VECTOR_CLONES_H_

#if defined(__x86_64__) && defined(__GNUC__) && !defined(__clang__)
#define MARLA_VECTOR_CLONES __attribute__((target_clones("arch=x86-64-v4", "arch=x86-64-v3", "default")))
#else
#define MARLA_VECTOR_CLONES
#endif

#endif  // MARLA_LEARNER_VECTOR_CLONES_H_
