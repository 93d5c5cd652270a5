# marla_learner: PPO in LibTorch. LibTorch is a PRIVATE dependency and never appears in a
# public header, so only the .cc files here pay its ~20 s compile time.

add_library(marla_learner STATIC ppo_learner.cc ppo_loss.cc ppo_math.cc)
target_link_libraries(marla_learner PUBLIC marla_common PRIVATE ${TORCH_LIBRARIES} marla_warnings)
target_include_directories(marla_learner SYSTEM PRIVATE ${TORCH_INCLUDE_DIRS})
# Tests of the loss terms include ppo_loss.h and need torch too.
add_library(marla_torch INTERFACE)
target_link_libraries(marla_torch INTERFACE ${TORCH_LIBRARIES})
target_include_directories(marla_torch SYSTEM INTERFACE ${TORCH_INCLUDE_DIRS})
