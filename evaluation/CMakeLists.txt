# marla_evaluation: the TeamPolicy contract (policy.h) and Evaluate, which plays a policy on a
# VecEnv over N episodes and summarises them in episode order (EvalStats).
add_library(marla_evaluation STATIC eval_stats.cc)
target_link_libraries(marla_evaluation PUBLIC marla_env PRIVATE marla_warnings)
target_compile_options(marla_evaluation PRIVATE -O3)
