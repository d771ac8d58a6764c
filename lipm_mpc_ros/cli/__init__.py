"""Command-line tools of lipm_mpc_ros (no ROS needed)."""
