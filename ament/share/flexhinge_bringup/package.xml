<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>flexhinge_bringup</name>
  <version>0.1.0</version>
  <description>Bring-up of the whole flexhinge rig graph from one params file, and the thesis experiment end to end on the emulated rig.</description>
  <maintainer email="flexhinge@example.org">flexhinge maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>flexhinge_msgs</exec_depend>
  <exec_depend>flexhinge_runtime</exec_depend>
  <exec_depend>flexhinge_plant</exec_depend>
  <exec_depend>flexhinge_control</exec_depend>
  <exec_depend>flexhinge_ident</exec_depend>
  <exec_depend>flexhinge_tuning</exec_depend>
  <exec_depend>flexhinge_robustness</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
