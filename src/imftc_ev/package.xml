<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>imftc_ev</name>
  <version>0.1.0</version>
  <description>Electric-vehicle longitudinal dynamics and driver speed reference (core + node).</description>
  <maintainer email="eng@imftc.dev">imftc engineers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>imftc_common</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
