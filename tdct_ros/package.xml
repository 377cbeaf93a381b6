<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>tdct_ros</name>
  <version>0.1.0</version>
  <description>ROS 2 adapters of the tdct suite: model node, device driver nodes, stiffness scheduler, recorder, experiment runner and bringup. Thin over tdct_model and hw_drivers.</description>
  <maintainer email="tdct-dev@example.org">tdct developers</maintainer>
  <license>Apache-2.0</license>

  <depend>rclpy</depend>
  <depend>std_msgs</depend>
  <depend>geometry_msgs</depend>
  <depend>sensor_msgs</depend>
  <depend>nav_msgs</depend>
  <depend>visualization_msgs</depend>
  <depend>diagnostic_msgs</depend>
  <depend>std_srvs</depend>
  <depend>tdct_msgs</depend>
  <exec_depend>tdct_model</exec_depend>
  <exec_depend>hw_drivers</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
