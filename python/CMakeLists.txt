# The Python module `marla` (pybind11): the simulator, the policies and the evaluator of
# marla_env, marla_policies and marla_comparison, with numpy arrays. Built into build/python/marla (the compiled
# _marla extension next to the pure-Python package files), so `PYTHONPATH=build/python` imports
# it. Optional: without pybind11 or the Python headers the rest of the build goes on without it.

if(MARLA_SANITIZE)
  # An instrumented extension only loads into a python started with the sanitizer runtime
  # preloaded; the sanitized build is for the C++ tests.
  message(STATUS "marla Python module: skipped in the sanitized build (MARLA_SANITIZE=${MARLA_SANITIZE})")
  return()
endif()

# Debian's interpreter, whose numpy and pybind11 are the packages deploy/setup.sh installs
# (a pyenv or virtualenv python earlier on PATH would lack them). -DPython_EXECUTABLE overrides.
if(NOT DEFINED Python_EXECUTABLE AND EXISTS /usr/bin/python3)
  set(Python_EXECUTABLE /usr/bin/python3 CACHE FILEPATH "Python the marla module is built for")
endif()
find_package(Python 3.8 COMPONENTS Interpreter Development.Module QUIET)
if(NOT Python_FOUND)
  message(STATUS "marla Python module: skipped (no Python 3 interpreter with development headers; "
                 "deploy/setup.sh installs python3-pybind11 and pybind11-dev)")
  return()
endif()
find_package(pybind11 2.6 CONFIG QUIET)
if(NOT pybind11_FOUND)
  message(STATUS "marla Python module: skipped (pybind11 not found; deploy/setup.sh installs "
                 "python3-pybind11 and pybind11-dev)")
  return()
endif()
message(STATUS "marla Python module: building for ${Python_EXECUTABLE} (${Python_VERSION}), pybind11 ${pybind11_VERSION}")

# The extension links the same static libraries as the binaries (the top level builds them as
# position-independent code); it needs no socket library: nothing of wire/ is in it.
pybind11_add_module(marla_python MODULE NO_EXTRAS bindings.cc)
set_target_properties(marla_python PROPERTIES
  OUTPUT_NAME _marla
  LIBRARY_OUTPUT_DIRECTORY ${CMAKE_CURRENT_BINARY_DIR}/marla)
target_link_libraries(marla_python PRIVATE marla_comparison marla_warnings)

# The pure-Python part of the package, copied next to the extension.
set(marla_py_files __init__.py parallel_env.py)
set(marla_py_copied)
foreach(f ${marla_py_files})
  add_custom_command(
    OUTPUT ${CMAKE_CURRENT_BINARY_DIR}/marla/${f}
    COMMAND ${CMAKE_COMMAND} -E copy ${CMAKE_CURRENT_SOURCE_DIR}/marla/${f} ${CMAKE_CURRENT_BINARY_DIR}/marla/${f}
    DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/marla/${f})
  list(APPEND marla_py_copied ${CMAKE_CURRENT_BINARY_DIR}/marla/${f})
endforeach()
add_custom_target(marla_python_files ALL DEPENDS ${marla_py_copied})
add_dependencies(marla_python marla_python_files)

# For tests/CMakeLists.txt: the interpreter to run the pytest suite with, where it has pytest.
execute_process(COMMAND ${Python_EXECUTABLE} -c "import pytest, numpy" RESULT_VARIABLE marla_pytest_rc
                OUTPUT_QUIET ERROR_QUIET)
if(marla_pytest_rc EQUAL 0)
  set(MARLA_PYTEST_PYTHON ${Python_EXECUTABLE} PARENT_SCOPE)
else()
  message(STATUS "marla Python module: its tests are skipped (${Python_EXECUTABLE} lacks pytest or numpy)")
endif()
