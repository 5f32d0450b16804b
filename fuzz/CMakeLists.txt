# libFuzzer targets for what reads users' files: the model-file loader and the trajectory CSV
# readers. libFuzzer needs clang; with any other compiler this directory adds nothing. Wired from
# the top level (it adds smoke tests); configure a separate build with -DCMAKE_CXX_COMPILER=clang++
# (.ci/run does, and fails when clang++ is missing).
#
# The libraries' sources are compiled into each fuzzer itself (not linked from racer_*) so that
# they carry libFuzzer's coverage instrumentation and ASan/UBSan, whatever flags the libraries use.
if(NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
  return()
endif()

if(NOT TARGET nlohmann_json::nlohmann_json)
  find_package(nlohmann_json 3 REQUIRED)
endif()
if(NOT TARGET Eigen3::Eigen)
  find_package(Eigen3 3.3 REQUIRED NO_MODULE)
endif()

# racer_add_fuzzer(NAME LIBS racer_x ... SEEDS dir MAX_LEN n LABEL stage): fuzz/NAME.cpp with the sources of LIBS,
# and a smoke test of a few thousand runs from the committed seeds (fuzz/seeds/<dir>; only read,
# new inputs go to a scratch corpus in the build tree).
function(racer_add_fuzzer name)
  cmake_parse_arguments(ARG "" "SEEDS;MAX_LEN;LABEL" "LIBS" ${ARGN})
  set(sources)
  foreach(lib ${ARG_LIBS})
    get_target_property(lib_sources ${lib} SOURCES)
    get_target_property(lib_dir ${lib} SOURCE_DIR)
    foreach(src ${lib_sources})
      if(IS_ABSOLUTE "${src}")
        list(APPEND sources "${src}")
      else()
        list(APPEND sources "${lib_dir}/${src}")
      endif()
    endforeach()
  endforeach()
  add_executable(${name} ${name}.cpp ${sources})
  set_target_properties(${name} PROPERTIES CXX_STANDARD 20 CXX_STANDARD_REQUIRED ON CXX_EXTENSIONS OFF)
  target_include_directories(${name} PRIVATE ${racer_SOURCE_DIR}/trainer)
  target_link_libraries(${name} PRIVATE nlohmann_json::nlohmann_json Eigen3::Eigen)
  target_compile_options(${name} PRIVATE -g -O1 -fno-omit-frame-pointer
    -fsanitize=fuzzer,address,undefined -fno-sanitize-recover=undefined)
  target_link_options(${name} PRIVATE -fsanitize=fuzzer,address,undefined)
  if(RACER_BUILD_TESTS)
    set(scratch ${CMAKE_CURRENT_BINARY_DIR}/corpus_${name})
    file(MAKE_DIRECTORY ${scratch})
    add_test(NAME ${name}_smoke
      COMMAND ${name} -runs=5000 -seed=1 -max_len=${ARG_MAX_LEN} -timeout=10
              -artifact_prefix=${CMAKE_CURRENT_BINARY_DIR}/ ${scratch} ${CMAKE_CURRENT_SOURCE_DIR}/seeds/${ARG_SEEDS})
    set_tests_properties(${name}_smoke PROPERTIES LABELS "${ARG_LABEL};fuzz" TIMEOUT 120)
  endif()
endfunction()

racer_add_fuzzer(fuzz_model_loader LIBS racer_common racer_data racer_eval racer_runtime SEEDS model_loader MAX_LEN 8192 LABEL runtime)
racer_add_fuzzer(fuzz_readers LIBS racer_common racer_data SEEDS readers MAX_LEN 4096 LABEL data)
