<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>flap_force_common</name>
  <version>0.1.0</version>
  <description>What every flap-force node shares, on both sides of the loop: the configuration base of the ROS-free cores (frozen dataclasses with validate(), strict from_dict/from_yaml), parameter specifications (default, unit, range, field), and the rclpy plumbing (declaration, refusal with the core's reason, QoS of the topic contract, diagnostics, main()). No nodes.</description>
  <maintainer email="flap-force@example.com">flap-force developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
