<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>hw_drivers</name>
  <version>0.1.0</version>
  <description>Device drivers of the tdct rig (one module per wire protocol) and their simulators. No ROS.</description>
  <maintainer email="tdct-dev@example.org">tdct developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-serial</exec_depend>
  <!-- python-can, canopen and hidapi: install with pip on the rig (docs/ros_environment.md). -->

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
