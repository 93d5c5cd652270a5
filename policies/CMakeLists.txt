# marla_policies: the team policies. The classical rules (threshold, random, fusion, aif,
# pooled), the Eigen actor and the policy that acts with it, and the observation model (the
# peer-evidence increments an actor observes through, fitted by playing aif).
add_library(marla_policies STATIC actor.cc actor_policy.cc aif_policy.cc classical_policies.cc observation_model.cc)
target_link_libraries(marla_policies PUBLIC marla_evaluation PRIVATE marla_warnings)
target_compile_options(marla_policies PRIVATE -O3)
