<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>throw_cell</name>
  <version>0.1.0</version>
  <description>
    A ROS 2 throwing cell: plans open-loop torque throws of a planar 3-DOF arm whose
    landing point is least sensitive to initial joint-angle errors and Coulomb
    friction, simulates them, and runs Monte-Carlo campaigns.
  </description>
  <maintainer email="throw-cell@example.com">throw_cell developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>action_msgs</exec_depend>
  <exec_depend>throw_interfaces</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-numba</exec_depend>  <!-- the compiled kernels -->
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>  <!-- the demo's report figures -->
  <exec_depend>pinocchio</exec_depend>  <!-- arm.description: a URDF's planar chain -->
  <exec_depend>example-robot-data</exec_depend>  <!-- config/ur5.yaml, config/panda.yaml -->
  <!-- pip only (no rosdep key; pinned in requirements.txt): rosbags (writing and reading
       bags), mcap (throw-cell recover) -->

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>
  <!-- pip only (requirements-dev.txt): pytest-timeout, pytest-repeat, mcap-ros2-support,
       import-linter, ruff, colcon-common-extensions, py-spy -->

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
