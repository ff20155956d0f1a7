<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>imftc_bringup</name>
  <version>0.1.0</version>
  <description>Monolithic reference simulator, MCAP recorder and replayer, observer swap tool and comparison report.</description>
  <maintainer email="eng@imftc.dev">imftc engineers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>imftc_common</exec_depend>
  <exec_depend>imftc_plant</exec_depend>
  <exec_depend>imftc_observers</exec_depend>
  <exec_depend>imftc_control</exec_depend>
  <exec_depend>imftc_ev</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>lifecycle_msgs</exec_depend>
  <exec_depend>python3-mcap-pip</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-pyarrow</exec_depend>
  <exec_depend>python3-distributed</exec_depend>
  <exec_depend>python3-websockets</exec_depend>
  <exec_depend>python3-foxglove-sdk-pip</exec_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
