<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>flexhinge_tuning</name>
  <version>0.1.0</version>
  <description>Offline FRF estimation and PPF/RFC tuning (H2 norm, modulus margin, grid search) from flexhinge bags.</description>
  <maintainer email="flexhinge@example.org">flexhinge maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>flexhinge_msgs</exec_depend>
  <exec_depend>flexhinge_runtime</exec_depend>
  <exec_depend>flexhinge_plant</exec_depend>
  <exec_depend>flexhinge_control</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
