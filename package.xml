<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>hexapod_ros</name>
  <version>0.1.0</version>
  <description>
    Kinematic characterisation, workspace guard, trajectory planning and laser-tracker calibration
    of a 6-6 Gough-Stewart hexapod (nominal MOOG FCS 5000E), after Blaise, Bonev et al. 2010.
  </description>
  <maintainer email="hexapod-ros@example.com">hexapod_ros developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>hexapod_interfaces</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>action_msgs</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>python3-numba</exec_depend>
  <exec_depend>python3-fastapi</exec_depend>
  <exec_depend>python3-uvicorn</exec_depend>
  <exec_depend>python3-rosbags-pip</exec_depend>
  <!-- Imported, without a rosdep key (rosdistro's rosdep/python.yaml has none): installed from PyPI,
       versions pinned in requirements.txt (make setup installs them). test_packaging.py checks this list
       against the imports. -->
  <!-- pip: ruckig (the trajectory planner's jerk-limited profiles) -->
  <!-- pip: zstandard (MCAP chunks, zstd) -->
  <!-- pip: lz4 (MCAP chunks, lz4) -->
  <!-- pip: threadpoolctl (the workspace report's BLAS threads) -->
  <!-- optional: linuxcnc, hal (LinuxCNC 2.9's own Python modules, for joint_driver_linuxcnc and the
       controller checks; from LinuxCNC's packages, imported only when LinuxCNC is used) -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
