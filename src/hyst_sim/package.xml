<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>hyst_sim</name>
  <version>0.1.0</version>
  <description>Simulated plants with backlash-like hysteresis (ROS 2 plant node and ROS-free core).</description>
  <maintainer email="maintainers@users.noreply.hystadaptive.example">Hystadaptive maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>hyst_node_common</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <!-- models: the model of a plant's Params type is bound when numba compiles a caller -->
  <exec_depend>python3-numba</exec_depend>

  <test_depend>ament_flake8</test_depend>
  <test_depend>ament_pep257</test_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
