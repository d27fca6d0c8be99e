cmake_minimum_required(VERSION 3.21)  # 3.21: the IMPORTED_TARGETS directory property used below
project(coghp_interfaces)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(geometry_msgs REQUIRED)
find_package(std_msgs REQUIRED)
find_package(action_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "action/ReachGoal.action"
  DEPENDENCIES geometry_msgs std_msgs action_msgs
)

# The ros-jazzy-* PyPI wheels export their Python targets with the include paths of the machine that built
# them (/opt/python/cp311-cp311/...), which exist nowhere else and fail CMake's generate step. Point those
# targets at this interpreter's headers instead; an apt or source ROS install has no such paths.
get_property(_imported DIRECTORY PROPERTY IMPORTED_TARGETS)
foreach(_target IN LISTS _imported)
  get_target_property(_includes ${_target} INTERFACE_INCLUDE_DIRECTORIES)
  if(_includes MATCHES "^/opt/python/")
    set_target_properties(${_target} PROPERTIES
      INTERFACE_INCLUDE_DIRECTORIES "${Python3_INCLUDE_DIRS};${Python3_NumPy_INCLUDE_DIRS}")
  endif()
endforeach()

ament_package()
