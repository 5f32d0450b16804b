# sumo_cf: drive racer's car-following models in SUMO.
#   racer_sumo_process  child processes (netconvert, sumo over TraCI), no SUMO library
#   racer_sumo_libsumo  sim/backend_impl.cpp against libsumo (in-process)
#   racer_sumo_libtraci the same source against libtraci (socket client of sumo / sumo-gui)
#   racer_sumo          sim/ (session, scenarios), control/ (controller, safety), measure/ (what a
#                       study measures), study/ (the studies); the backend is chosen at run time
#   racer-sumo          the CLI: platoon, ring, bottleneck, sweep (dispatch: racer_subcommand, trainer/cli)
find_package(pugixml REQUIRED)
find_package(ZLIB REQUIRED)  # SUMO reads .gz networks, routes and additional files: so does racer

add_library(racer_sumo_process STATIC sim/process.cpp)
target_include_directories(racer_sumo_process PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(racer_sumo_process PUBLIC racer_common PRIVATE racer_warnings)

add_library(racer_sumo_libsumo STATIC sim/backend_impl.cpp)
target_link_libraries(racer_sumo_libsumo PUBLIC racer_sumo_process SUMO::libsumocpp PRIVATE racer_warnings)

add_library(racer_sumo_libtraci STATIC sim/backend_impl.cpp)
target_compile_definitions(racer_sumo_libtraci PRIVATE RACER_SUMO_LIBTRACI)
target_link_libraries(racer_sumo_libtraci PUBLIC racer_sumo_process SUMO::libtracicpp PRIVATE racer_warnings)

add_library(racer_sumo STATIC
  sim/session.cpp
  sim/xml.cpp
  sim/scenario.cpp
  sim/user_scenario.cpp
  control/safety.cpp
  control/controller.cpp
  study/leader_profile.cpp
  measure/trace.cpp
  measure/metrics.cpp
  measure/emissions.cpp
  study/mixed.cpp
  study/fleet_catalog.cpp
  measure/run_metrics.cpp
  measure/string_stability.cpp
  measure/envelope_check.cpp
  study/study_common.cpp
  study/sweep.cpp
  study/sweep_job.cpp
  study/sweep_store.cpp
  study/sweep_report.cpp
  study/platoon.cpp
  study/ring.cpp
  study/bottleneck.cpp
  study/fleet_driver.cpp
  study/road_drivers.cpp
  study/scenario_run.cpp
  study/onramp.cpp
)
target_link_libraries(racer_sumo PUBLIC racer_sumo_libsumo racer_sumo_libtraci racer_runtime racer_eval racer_data
  pugixml::pugixml PRIVATE ZLIB::ZLIB racer_warnings)

file(GLOB RACER_SUMO_COMMANDS CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/cli/cmd_*.cpp)
add_executable(racer-sumo cli/main.cpp cli/common.cpp ${RACER_SUMO_COMMANDS})
target_link_libraries(racer-sumo PRIVATE racer_subcommand racer_sumo CLI11::CLI11 racer_warnings)
# sweep runs scripts/plot_sweep.py after its report when it finds it here.
target_compile_definitions(racer-sumo PRIVATE RACER_SCRIPTS_DIR="${PROJECT_SOURCE_DIR}/scripts")
install(TARGETS racer-sumo RUNTIME DESTINATION bin)
