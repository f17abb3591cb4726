<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>softarm_control</name>
  <version>0.1.0</version>
  <description>softarm control: configuration controller (Algorithm 2), positioner (Algorithm 5), recorder, experiments and bringup.</description>
  <maintainer email="softarm@softarm.example.org">softarm engineers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>softarm</exec_depend>
  <exec_depend>softarm_msgs</exec_depend>
  <exec_depend>softarm_drivers</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>softarm_ros</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>action_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
