"""cp_ptp_planner: PTP and CP trajectory generation (core) and a ROS 2 trajectory server."""

__version__ = '0.1.0'
