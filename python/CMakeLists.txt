# `import racer`: a pybind11 extension (racer._racer) over the same libraries racer-train links
# (runtime, certify, ...), plus the pure-Python package python/racer/, both placed in
# build/python/racer/ so that PYTHONPATH=build/python imports it (docs/python.md).
# Debian's pybind11-dev; without it the module is skipped and everything else builds.
# Not in sanitizer builds: an ASan/TSan-instrumented extension cannot be loaded into the
# uninstrumented interpreter (the runtime must come first), so there is nothing to test there.
if(RACER_SANITIZE OR RACER_TSAN)
  message(STATUS "racer Python module skipped: not built with RACER_SANITIZE or RACER_TSAN")
  return()
endif()
# Debian's interpreter by default: it is the one python3-numpy, python3-pandas and python3-pytest
# install into (another python3, e.g. pyenv's, may come first on PATH); -DPython3_EXECUTABLE=...
# picks a different one.
if(NOT DEFINED Python3_EXECUTABLE AND EXISTS /usr/bin/python3)
  set(Python3_EXECUTABLE /usr/bin/python3)
endif()
find_package(Python3 COMPONENTS Interpreter Development.Module)
if(Python3_FOUND)
  # pybind11's config finds Python through CMake's FindPython when asked to; use the interpreter
  # found above so the module's ABI tag matches the python3 the tests run.
  set(PYBIND11_FINDPYTHON ON)
  set(Python_EXECUTABLE ${Python3_EXECUTABLE})
  find_package(pybind11 CONFIG QUIET)
endif()
if(NOT Python3_FOUND OR NOT pybind11_FOUND)
  message(STATUS "racer Python module skipped: needs Python 3 (with its headers) and pybind11 "
                 "(Debian: python3-dev pybind11-dev)")
  return()
endif()
message(STATUS "racer Python module: ${Python3_EXECUTABLE}, pybind11 ${pybind11_VERSION}")

# A Python extension is a shared object, so every static library it links must be compiled as
# position-independent code (thread_local scratch and global data cannot be relocated otherwise).
# The executables link the same objects: one compile of each source.
set(RACER_PY_LIBS racer_common racer_data racer_eval racer_runtime racer_autodiff racer_net racer_certify)
# racer.sumo.Controller needs racer-sumo's driver: without SUMO (-DRACER_WITH_SUMO=OFF) the module
# is built without it, and racer.sumo.Controller says so.
if(TARGET racer_sumo)
  list(APPEND RACER_PY_LIBS racer_sumo racer_sumo_process racer_sumo_libsumo racer_sumo_libtraci)
endif()
set_target_properties(${RACER_PY_LIBS} PROPERTIES POSITION_INDEPENDENT_CODE ON)

set(RACER_PY_DIR ${PROJECT_BINARY_DIR}/python/racer)
# NO_EXTRAS: no LTO (the static libraries are not LTO objects, so it would only slow the link).
pybind11_add_module(racer_py MODULE NO_EXTRAS src/module.cpp)
target_link_libraries(racer_py PRIVATE racer_runtime racer_certify racer_eval racer_warnings)
if(TARGET racer_sumo)
  target_sources(racer_py PRIVATE src/sumo_controller.cpp)
  target_link_libraries(racer_py PRIVATE racer_sumo)
  target_compile_definitions(racer_py PRIVATE RACER_PY_WITH_SUMO)
endif()
# The module's import name is racer._racer; the static libraries' symbols stay inside it (no clash
# with another extension that links a different Eigen or nlohmann-json).
set_target_properties(racer_py PROPERTIES OUTPUT_NAME _racer LIBRARY_OUTPUT_DIRECTORY ${RACER_PY_DIR})
# --as-needed: racer.sumo.Controller drives SUMO through the user's Python traci or libsumo module
# (python/src/sumo_controller.cpp), never through SUMO's C++ libraries racer_sumo links for its
# sessions, so those shared libraries are not loaded by `import racer` (a second copy of SUMO in
# the process beside Python's libsumo).
target_link_options(racer_py PRIVATE -Wl,--exclude-libs,ALL -Wl,--as-needed)

# The pure-Python part, copied next to the extension on every build (so an edit shows up after
# `cmake --build`, and build/python never points back into the source tree).
file(GLOB RACER_PY_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/racer/*.py)
set(RACER_PY_COPIES)
foreach(src ${RACER_PY_SOURCES})
  get_filename_component(name ${src} NAME)
  add_custom_command(OUTPUT ${RACER_PY_DIR}/${name}
    COMMAND ${CMAKE_COMMAND} -E copy_if_different ${src} ${RACER_PY_DIR}/${name}
    DEPENDS ${src} COMMENT "racer Python package: ${name}")
  list(APPEND RACER_PY_COPIES ${RACER_PY_DIR}/${name})
endforeach()
add_custom_target(racer_py_package ALL DEPENDS ${RACER_PY_COPIES})
add_dependencies(racer_py racer_py_package)

# The pytest suite, run by CTest (label python) with the freshly built package and executables.
if(RACER_BUILD_TESTS)
  execute_process(COMMAND ${Python3_EXECUTABLE} -c "import pytest, numpy"
                  RESULT_VARIABLE RACER_PY_HAVE_PYTEST OUTPUT_QUIET ERROR_QUIET)
  if(RACER_PY_HAVE_PYTEST EQUAL 0)
    add_test(NAME python_racer
             COMMAND ${Python3_EXECUTABLE} -m pytest -q -p no:cacheprovider ${CMAKE_CURRENT_SOURCE_DIR}/tests
             WORKING_DIRECTORY ${PROJECT_BINARY_DIR})
    set_tests_properties(python_racer PROPERTIES LABELS python TIMEOUT 900
      # No bytecode next to the sources (the tests run from python/tests).
      ENVIRONMENT "PYTHONPATH=${PROJECT_BINARY_DIR}/python;RACER_BIN=${PROJECT_BINARY_DIR}/bin;SUMO_HOME=/usr/share/sumo;PYTHONDONTWRITEBYTECODE=1")
  else()
    message(STATUS "racer Python tests skipped: ${Python3_EXECUTABLE} lacks pytest or numpy "
                   "(Debian: python3-pytest python3-numpy)")
  endif()
endif()
