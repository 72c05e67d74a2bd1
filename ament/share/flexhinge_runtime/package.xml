<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>flexhinge_runtime</name>
  <version>0.1.0</version>
  <description>Shared node infrastructure of the flexhinge emulated rig: the declared-once parameter mechanism, node start and stop, and the parameter command-line tool.</description>
  <maintainer email="flexhinge@example.org">flexhinge maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>python3-yaml</exec_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
