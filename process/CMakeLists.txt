# marla_process: what a MARLA process needs around its work, with no simulation in it: command
# lines (exit status 2 on a bad option), SIGINT/SIGTERM, progress lines, child processes, quoting
# of untrusted text, the Prometheus text format, checkpoint files (atomic, CRC-checked), and the
# heap's thresholds for large short-lived buffers.
add_library(marla_process STATIC checkpoint_file.cc heap.cc progress.cc prometheus_text.cc quoted.cc stop_signal.cc subprocess.cc)
target_include_directories(marla_process PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(marla_process PUBLIC marla_proto PRIVATE ZLIB::ZLIB marla_warnings)
target_compile_options(marla_process PRIVATE -O3)
