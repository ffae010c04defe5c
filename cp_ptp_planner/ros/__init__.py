"""rclpy nodes and message conversion: thin wrappers around :mod:`cp_ptp_planner.core`."""
