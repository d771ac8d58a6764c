"""The ROS 2 adapters of lipm_mpc_ros: everything that imports rclpy or ROS messages.

* :mod:`.mpc_node`, :mod:`.fake_robot_node`, :mod:`.footstep_plan_publisher`:
  the three nodes (``ros2 run lipm_mpc_ros <name>``);
* :mod:`.demo`: starts them as processes and walks a plan (``make demo``);
* :mod:`.messages` (conversions between messages and core objects, QoS),
  :mod:`.parameters` (ROS parameters declared from the core's settings),
  :mod:`.diagnostics` (``/diagnostics`` and guarded callbacks),
  :mod:`.runtime` (spinning, signals, the state-triggered tick): shared by
  the nodes, written once;
* :mod:`.bag` (ROS 2 bags in MCAP, as rosbag2 writes them), :mod:`.recorder`
  (a walk as a bag: live subscriptions, or the offline simulation's ticks),
  :mod:`.markers` (the RViz ``footstep_markers``);
* :mod:`.processes`: nodes as child processes (environment, command line,
  SIGTERM then SIGKILL), for the demo, the topic-level benchmarks and the
  integration tests' harness; it imports no ROS package.

Imports go one way: these modules import the core (``lipm_mpc_ros.*``), the
core never imports them.
"""
