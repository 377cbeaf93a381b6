<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>tdct_model</name>
  <version>0.1.0</version>
  <description>Mechanics model of the TDCT soft robot (shooting solver, compliance, inverse, analyses). Pure numpy/scipy/numba, no ROS.</description>
  <maintainer email="tdct-dev@example.org">tdct developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <!-- numba has no rosdep key: install it with pip on the rig (docs/ros_environment.md). -->

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
