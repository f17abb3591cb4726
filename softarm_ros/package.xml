<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>softarm_ros</name>
  <version>0.1.0</version>
  <description>rclpy plumbing shared by softarm's nodes: main (run), lifecycle and autostart, typed parameters, stamps, diagnostics, share paths, latched stops, and an executor and action client/server that work around rclpy 7.1 (Jazzy) bugs.</description>
  <maintainer email="softarm@softarm.example.org">softarm engineers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>lifecycle_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>std_srvs</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>softarm_msgs</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
