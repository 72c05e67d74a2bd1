<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>flexhinge_foxglove</name>
  <version>0.1.0</version>
  <description>Foxglove WebSocket bridge to the running flexhinge graph: every topic as raw CDR with its ros2msg schema, every node's parameters settable through its validated set_parameters service, Trigger services callable, and a layout for the rig.</description>
  <maintainer email="flexhinge@example.org">flexhinge maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>flexhinge_msgs</exec_depend>
  <exec_depend>flexhinge_runtime</exec_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
