<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>lipm_mpc_ros</name>
  <version>0.1.0</version>
  <description>
    Online walking-pattern generation for a biped: a linear-inverted-pendulum
    model-predictive controller that tracks a footstep plan by keeping the ZMP
    inside the support polygon, with a fake robot and a footstep-plan publisher
    as rclpy nodes.
  </description>
  <maintainer email="maintainers@lipm-mpc.dev">lipm_mpc_ros maintainers</maintainer>
  <license>Apache-2.0</license>

  <!-- Every key below resolves with rosdep for Jazzy on Ubuntu 24.04 (checked against
       ros/rosdistro: jazzy/distribution.yaml and rosdep/python.yaml; the list and where
       each key was found are in test/test_package_xml.py). The Python packages without
       a rosdep key are pip installs (README, "Building with colcon"):
       threadpoolctl (BLAS threads), mcap (bags), and for the tests rosbags. -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>lifecycle_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-numba</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <!-- The rosdep key proxsuite maps to the ROS release of proxsuite; if
       `python3 -c "import proxsuite"` still fails after rosdep, install the
       PyPI wheel: `pip install proxsuite` (README, "Building with colcon"). -->
  <exec_depend>proxsuite</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
