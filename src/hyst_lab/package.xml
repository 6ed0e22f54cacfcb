<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>hyst_lab</name>
  <version>0.1.0</version>
  <description>Experiment tools: the hyst CLI, in-process simulation, metrics, plots and a bag recorder node.</description>
  <maintainer email="maintainers@users.noreply.hystadaptive.example">Hystadaptive maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>hyst_node_common</exec_depend>
  <exec_depend>hyst_sim</exec_depend>
  <exec_depend>adaptive_ctrl</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <!-- The recorder and hyst replay import the recorded message types by name
       (std_msgs, sensor_msgs, rosgraph_msgs) and read their .msg definitions. -->
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <!-- share/hyst_lab/launch/: paper.launch.py and arm.launch.py (ros2 launch); they find
       the installed paper.yaml with ament_index_python. -->
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-numba</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <!-- rosdep keys of ros/rosdistro rosdep/python.yaml that install from PyPI: rosbags, and
       mcap-ros2-support, which requires mcap (the module hyst_lab imports). -->
  <exec_depend>python3-rosbags-pip</exec_depend>
  <exec_depend>mcap-ros2-support</exec_depend>
  <!-- The live view (hyst_lab.live) imports foxglove, of the PyPI package foxglove-sdk
       (pip install foxglove-sdk==0.30.3). ros/rosdistro has no key for it (Jazzy releases
       foxglove_bridge and foxglove_msgs from that repository, not the Python SDK): this
       pip key, named as python3-rosbags-pip is, needs a rosdep source that defines it. -->
  <exec_depend>python3-foxglove-sdk-pip</exec_depend>
  <!-- PyPI only, no rosdep key: dask[distributed] (parameter sweeps on a dask cluster;
       pip install 'dask[distributed]', pinned in the repository's requirements.txt). -->

  <test_depend>ament_flake8</test_depend>
  <test_depend>ament_pep257</test_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
