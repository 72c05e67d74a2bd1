<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>flexhinge_fit</name>
  <version>0.1.0</version>
  <description>Model updating: a hinge calibration fitted to identification bags (vector fitting), and its held-out check.</description>
  <maintainer email="flexhinge@example.org">flexhinge maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>flexhinge_plant</exec_depend>
  <exec_depend>flexhinge_control</exec_depend>
  <exec_depend>flexhinge_ident</exec_depend>
  <exec_depend>flexhinge_tuning</exec_depend>
  <exec_depend>flexhinge_bringup</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
