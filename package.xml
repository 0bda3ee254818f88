<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>crane_brake_sim</name>
  <version>0.3.0</version>
  <description>Real-time emergency-braking simulation of an overhead crane hoist (Niu and Ouyang 2020): flexible girders, elastic drivetrain and rope, two stick-slip brakes; telemetry topics and MCAP recording.</description>
  <maintainer email="dev@crane-brake-sim.invalid">crane_brake_sim developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>ros2launch</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <!-- rosdep pip key: installs mcap-ros2-support from PyPI, which brings mcap (the writer
       this package also imports). There is no separate key for mcap. -->
  <exec_depend>mcap-ros2-support</exec_depend>
  <!-- pyarrow (sweep/montecarlo Parquet tables) and dask[distributed] (cluster runs) have no
       rosdep keys; they are optional: pip install "crane_brake_sim[studies]" or
       pip install pyarrow "dask[distributed]" (docs/installation.md, "Dependencies"). -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
