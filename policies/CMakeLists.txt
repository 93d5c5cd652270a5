# marla_policies: the team policies. The classical rules (threshold, random, fusion, aif,
# pooled, pooled-code), the Eigen actor (its inner loops in dense_kernels, one version per instruction set)
# and the policy that acts with it, and the observation model (the
# peer-evidence increments an actor observes through, fitted by playing aif).
add_library(marla_policies STATIC actor.cc actor_average.cc actor_policy.cc dense_kernels.cc aif_policy.cc classical_policies.cc pooled_code_policy.cc observation_model.cc)
target_link_libraries(marla_policies PUBLIC marla_evaluation PRIVATE marla_warnings)
target_compile_options(marla_policies PRIVATE -O3)
# Without it GCC keeps the clamp of the kernels' tanh as a branch, so no version of the loop is
# vectorized; the kernels never read the floating-point exception flags.
set_source_files_properties(dense_kernels.cc PROPERTIES COMPILE_OPTIONS -fno-trapping-math)
