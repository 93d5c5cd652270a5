# marla_comparison: the evaluation front end. A policy from its text (a classical rule or a
# checkpoint, held to its scenario and observation model) and the report that compares policies
# on the same episodes. Used by marla eval, marla-agent, marla render and the Python module.
add_library(marla_comparison STATIC eval_report.cc make_policy.cc)
target_link_libraries(marla_comparison PUBLIC marla_policies nlohmann_json::nlohmann_json PRIVATE marla_warnings)
