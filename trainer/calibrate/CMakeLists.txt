# Ceres problems: one-step acceleration objective and trajectory (closed-loop spacing) objective,
# for every physical model of physical_laws.h; and a calibrated law as a SUMO vType (sumo_vtype).
find_package(pugixml REQUIRED)
add_library(racer_calibrate STATIC calibrate.cpp sumo_vtype.cpp)
target_link_libraries(racer_calibrate PUBLIC racer_data racer_models racer_eval Ceres::ceres
  PRIVATE pugixml::pugixml racer_warnings)
