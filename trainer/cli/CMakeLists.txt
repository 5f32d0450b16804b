# racer-train: one file per subcommand (an options struct and a run function each), registered
# with the dispatcher in main.cpp through a static Subcommand object.
# racer_subcommand: the subcommand registry and main()'s dispatch, shared with racer-sumo.
add_library(racer_subcommand STATIC subcommand.cpp)
target_link_libraries(racer_subcommand PUBLIC racer_common CLI11::CLI11 PRIVATE racer_warnings)

file(GLOB RACER_TRAIN_COMMANDS CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/cmd_*.cpp)
add_executable(racer-train main.cpp cli_common.cpp compare_report.cpp compare_run.cpp catalog_report.cpp ${RACER_TRAIN_COMMANDS})
target_link_libraries(racer-train PRIVATE racer_subcommand racer_data racer_calibrate racer_eval racer_runtime
  CLI11::CLI11 racer_warnings)
if(TARGET racer_train)
  target_link_libraries(racer-train PRIVATE racer_train)
endif()
if(TARGET racer_certify)
  target_link_libraries(racer-train PRIVATE racer_certify)
endif()
install(TARGETS racer-train RUNTIME DESTINATION bin)
