# The trainer: one static library per pipeline stage, then the racer-train executable.
# Dependency order (each may use only those before it):
#   common -> data -> models -> autodiff -> calibrate -> eval -> runtime -> net -> train -> certify -> cli
# (certify uses net, never train: the verifier does not depend on the trainer)
foreach(stage common data models autodiff calibrate eval runtime net train certify)
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${stage}/CMakeLists.txt)
    add_subdirectory(${stage})
  endif()
endforeach()
add_subdirectory(cli)
