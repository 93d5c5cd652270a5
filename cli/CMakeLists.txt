# The `marla` command: thin main over marla_cli (one file per subcommand).
add_library(marla_cli STATIC average_command.cc eval_command.cc experiment.cc experiment_cells.cc experiment_command.cc find_script.cc
                             keygen_command.cc local_cluster.cc render_command.cc train_command.cc trainer.cc)
target_link_libraries(marla_cli PUBLIC marla_comparison marla_rollout marla_learner CLI11::CLI11 PRIVATE nlohmann_json::nlohmann_json marla_warnings)

add_executable(marla marla_main.cc)
target_link_libraries(marla PRIVATE marla_cli marla_warnings)

# The Python scripts `marla` runs, where FindScript (cli/find_script.h) looks: share/marla/ beside
# the executable's bin/ directory. Copied into the build tree whenever they change, so
# build/bin/marla runs the current ones.
set(MARLA_SCRIPTS ${PROJECT_SOURCE_DIR}/reports/report.py ${PROJECT_SOURCE_DIR}/reports/scheme_report.py
                  ${PROJECT_SOURCE_DIR}/reports/render.py)
set(MARLA_SCRIPTS_COPIED)
foreach(script ${MARLA_SCRIPTS})
  get_filename_component(name ${script} NAME)
  set(copy ${CMAKE_BINARY_DIR}/share/marla/${name})
  add_custom_command(OUTPUT ${copy} COMMAND ${CMAKE_COMMAND} -E copy ${script} ${copy} DEPENDS ${script}
                     COMMENT "Copying ${name} to share/marla")
  list(APPEND MARLA_SCRIPTS_COPIED ${copy})
endforeach()
add_custom_target(marla_scripts DEPENDS ${MARLA_SCRIPTS_COPIED})
add_dependencies(marla marla_scripts)

# `cmake --install build --prefix P`: P/bin/marla with the learner and worker it starts (found
# next to it, cli/local_cluster.h) and P/share/marla/ with its scripts. The installed binaries
# keep the link directories (LibTorch's) in their RPATH.
set_target_properties(marla marla-learner marla-worker PROPERTIES INSTALL_RPATH_USE_LINK_PATH TRUE)
install(TARGETS marla marla-learner marla-worker RUNTIME DESTINATION bin)
install(FILES ${MARLA_SCRIPTS} DESTINATION share/marla)
