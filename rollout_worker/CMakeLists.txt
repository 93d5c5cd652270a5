# marla_rollout: drives environments with a policy (evaluation now; trajectory collection for
# the learner later) and renders evaluation reports.
add_library(marla_rollout STATIC collector.cc evaluate.cc eval_report.cc)
target_link_libraries(marla_rollout PUBLIC marla_common nlohmann_json::nlohmann_json PRIVATE marla_warnings)
