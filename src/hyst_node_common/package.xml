<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>hyst_node_common</name>
  <version>0.1.0</version>
  <description>What every hyst node shares: parameter schemas and files, ROS parameter declaration, the node runtime, topic names and QoS.</description>
  <maintainer email="maintainers@users.noreply.hystadaptive.example">Hystadaptive maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <!-- numba_jit: the kernels of hyst_sim and adaptive_ctrl compile through it (llvmlite comes with numba) -->
  <exec_depend>python3-numba</exec_depend>
  <!-- lean_executor reads the commands (Float64MultiArray) itself; diagnostics publishes
       the health statuses on /diagnostics. -->
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>

  <test_depend>ament_flake8</test_depend>
  <test_depend>ament_pep257</test_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
