cmake_minimum_required(VERSION 3.16)
project(throw_interfaces)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(action_msgs REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(geometry_msgs REQUIRED)
find_package(rcl_interfaces REQUIRED)
find_package(std_msgs REQUIRED)
find_package(trajectory_msgs REQUIRED)

# rclpy needs the C type supports only. THROW_INTERFACES_PYTHON_ONLY (the venv's
# `make setup`) skips the C++ generators, about 40% of the build's CPU time; a colcon
# build leaves it off and generates every type support.
option(THROW_INTERFACES_PYTHON_ONLY "generate only what rclpy uses (no C++ type supports)" OFF)
if(THROW_INTERFACES_PYTHON_ONLY)
  list(FILTER AMENT_EXTENSIONS_rosidl_generate_idl_interfaces EXCLUDE REGEX
    "^rosidl_(generator_cpp|typesupport_cpp|typesupport_introspection_cpp|typesupport_fastrtps_cpp):")
endif()

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/Landing.msg"
  "msg/ModelPerturbation.msg"
  "msg/MonteCarloStatistics.msg"
  "msg/ReleaseState.msg"
  "msg/ThrowPlan.msg"
  "msg/UncertaintySource.msg"
  "srv/PlanThrow.srv"
  "srv/StartRecording.srv"
  "srv/StopRecording.srv"
  "action/ExecuteThrow.action"
  "action/ExecuteTrials.action"
  "action/RunMonteCarlo.action"
  "action/Identify.action"
  DEPENDENCIES action_msgs builtin_interfaces geometry_msgs rcl_interfaces std_msgs
    trajectory_msgs
)

# The PyPI wheels of ROS 2 export *__rosidl_generator_py targets whose include
# directories name the Python and NumPy headers of the machine that built the
# wheels. Point them at this interpreter's headers so the generate step works.
find_package(Python3 REQUIRED COMPONENTS Interpreter Development NumPy)
foreach(dep action_msgs builtin_interfaces geometry_msgs rcl_interfaces std_msgs
    trajectory_msgs service_msgs unique_identifier_msgs)
  set(target "${dep}::${dep}__rosidl_generator_py")
  if(TARGET ${target})
    set_target_properties(${target} PROPERTIES INTERFACE_INCLUDE_DIRECTORIES
      "${Python3_INCLUDE_DIRS};${Python3_NumPy_INCLUDE_DIRS}")
  endif()
endforeach()

ament_export_dependencies(rosidl_default_runtime)
ament_package()
