# libFuzzer target for the model-file loader. libFuzzer needs clang; with any other compiler this
# directory adds nothing. Wire it from the top level after tests/ (it adds a smoke test):
#   if(CMAKE_CXX_COMPILER_ID MATCHES "Clang") add_subdirectory(fuzz) endif()
# and configure a separate build with -DCMAKE_CXX_COMPILER=clang++.
#
# The loader's sources are compiled into the fuzzer itself (not linked from racer_runtime) so that
# they carry libFuzzer's coverage instrumentation and ASan/UBSan, whatever flags the libraries use.
if(NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
  return()
endif()

set(RACER_FUZZ_SOURCES)
foreach(lib racer_common racer_runtime)
  get_target_property(lib_sources ${lib} SOURCES)
  get_target_property(lib_dir ${lib} SOURCE_DIR)
  foreach(src ${lib_sources})
    if(IS_ABSOLUTE "${src}")
      list(APPEND RACER_FUZZ_SOURCES "${src}")
    else()
      list(APPEND RACER_FUZZ_SOURCES "${lib_dir}/${src}")
    endif()
  endforeach()
endforeach()

if(NOT TARGET nlohmann_json::nlohmann_json)
  find_package(nlohmann_json 3 REQUIRED)
endif()
if(NOT TARGET Eigen3::Eigen)
  find_package(Eigen3 3.3 REQUIRED NO_MODULE)
endif()

add_executable(fuzz_model_loader fuzz_model_loader.cpp ${RACER_FUZZ_SOURCES})
set_target_properties(fuzz_model_loader PROPERTIES CXX_STANDARD 20 CXX_STANDARD_REQUIRED ON CXX_EXTENSIONS OFF)
target_include_directories(fuzz_model_loader PRIVATE ${racer_SOURCE_DIR}/trainer)
target_link_libraries(fuzz_model_loader PRIVATE nlohmann_json::nlohmann_json Eigen3::Eigen)
target_compile_options(fuzz_model_loader PRIVATE -g -O1 -fno-omit-frame-pointer
  -fsanitize=fuzzer,address,undefined -fno-sanitize-recover=undefined)
target_link_options(fuzz_model_loader PRIVATE -fsanitize=fuzzer,address,undefined)

# Smoke test: a few thousand runs from the seeds (valid and corrupt files). New inputs go to a
# scratch corpus in the build tree; the committed seeds are only read.
if(RACER_BUILD_TESTS)
  set(scratch ${CMAKE_CURRENT_BINARY_DIR}/corpus)
  file(MAKE_DIRECTORY ${scratch})
  add_test(NAME fuzz_model_loader_smoke
    COMMAND fuzz_model_loader -runs=5000 -seed=1 -max_len=8192 -timeout=10 ${scratch}
            ${CMAKE_CURRENT_SOURCE_DIR}/seeds)
  set_tests_properties(fuzz_model_loader_smoke PROPERTIES LABELS "runtime;fuzz" TIMEOUT 120)
endif()
