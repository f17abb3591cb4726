<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>softarm_drivers</name>
  <version>0.1.0</version>
  <description>softarm hardware drivers: 16 Pololu Jrk linear-actuator controllers and the Pololu Tic rotary stage.</description>
  <maintainer email="softarm@softarm.example.org">softarm engineers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>softarm</exec_depend>
  <exec_depend>softarm_msgs</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>softarm_ros</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>lifecycle_msgs</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>softarm_sim</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
