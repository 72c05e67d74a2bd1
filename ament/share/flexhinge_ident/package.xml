<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>flexhinge_ident</name>
  <version>0.1.0</version>
  <description>Chirp identification, rosbag2-compatible MCAP recording, replay and recovery for the flexhinge emulated rig.</description>
  <maintainer email="flexhinge@example.org">flexhinge maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>flexhinge_runtime</exec_depend>
  <exec_depend>flexhinge_msgs</exec_depend>
  <exec_depend>flexhinge_plant</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
