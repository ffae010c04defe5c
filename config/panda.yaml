# Parameters of the trajectory server and the simulated arm for a Franka Panda from
# example-robot-data (7 planned joints; the fingers stay fixed).
# Use: .venv/bin/trajectory_server --ros-args --params-file config/panda.yaml
#      .venv/bin/arm_sim --ros-args --params-file config/panda.yaml
# Types as in doc/parameters.md: write doubles with a decimal point (1.0; 1 is taken as 1.0
# too). The list parameters default to the robot model (config/robots.yaml); uncomment
# them to override.
trajectory_server:
  ros__parameters:
    robot: panda
    urdf_path: ''
    base_frame: ''              # empty: from config/robots.yaml (panda_link0)
    tip_frame: ''               # empty: from config/robots.yaml (panda_hand_tcp)
    # joint_names: [panda_joint1, panda_joint2, panda_joint3, panda_joint4,
    #               panda_joint5, panda_joint6, panda_joint7]
    # home_position: [0.0, -0.7853982, 0.0, -2.3561945, 0.0, 1.5707963, 0.7853982]
    # joint_limits.max_acceleration: [15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0]  # rad/s^2
    # joint_limits.max_jerk: [7500.0, 3750.0, 5000.0, 6250.0, 7500.0, 10000.0, 10000.0]  # rad/s^3
    sampling_rate: 250          # Hz, 1..1000
    stream_process: true        # false: stream from a thread of the server
    stream_horizon: 0.02        # s, (0, 0.1]; setpoints produced this far ahead
    stream_priority: 50         # SCHED_FIFO priority of the stream, 0..99; 0: normal
    stream_cpu_latency: -1      # PM QoS CPU latency (us) held while streaming; -1: none
    request_priority: 0         # SCHED_FIFO priority of request planning, 0..98; < stream
    ptp:
      profile: trapezoid        # trapezoid | sine | jerk (joint_limits.max_jerk)
      sync: sync                # async | sync | full
      velocity_scaling: 1.0     # (0, 1]
      acceleration_scaling: 1.0 # (0, 1]
    cartesian:
      max_velocity: 0.25              # m/s
      max_acceleration: 1.0           # m/s^2
      max_angular_velocity: 1.0       # rad/s
      max_angular_acceleration: 2.0   # rad/s^2
      max_jerk: 10.0                  # m/s^3 (profile jerk)
      max_angular_jerk: 20.0          # rad/s^3 (profile jerk)
      profile: trapezoid              # trapezoid | sine | jerk
      orientation: slerp              # slerp | euler
      retiming: limits                # limits | uniform | optimal
    blend_radius: 0.0           # m, [0, 1]; fly-by radius at junctions, 0: exact stop
    spline:
      kind: hermite             # hermite | bezier
      tau: 1.0                  # (0, 5]
    # IK tuning; the defaults are those of cp_ptp_planner.core.kinematics.IKOptions:
    # ik.max_iterations: 40          # per attempt
    # ik.tolerance: 1.0e-10          # SE3 log error norm
    # ik.damping: 1.0e-10
    # ik.max_restarts: 40
    # ik.position_tolerance: 1.0e-06     # m
    # ik.orientation_tolerance: 1.0e-06  # rad
    # ik.max_step: 1.0                   # rad
    # ik.error_damping: 0.01
    # ik.stall_iterations: 6
    # ik.solutions: 4                   # IK solutions compared for the nearest
    collision:                  # checked before a plan is accepted (doc/collisions.md)
      enabled: true             # live
      padding: 0.01             # m, obstacles grown by this (live)
      max_step: 0.005           # m, largest robot motion between two checks (live)
      objects_file: ''                   # e.g. my_cell.yaml (format: config/ur5_obstacles.yaml)
    on_new_request: queue       # queue | replace | reject
    initial_state: wait         # wait (for joint_states) | home (plan from home_position)
    replace_margin: 0.1         # s

arm_sim:
  ros__parameters:
    robot: panda
    urdf_path: ''
    # joint_names: [panda_joint1, panda_joint2, panda_joint3, panda_joint4,
    #               panda_joint5, panda_joint6, panda_joint7]
    # initial_positions: [0.0, -0.7853982, 0.0, -2.3561945, 0.0, 1.5707963, 0.7853982]  # rad
    publish_rate: 250                 # Hz, 1..10000
    tracking_time_constant: 0.0       # s; 0: ideal tracking
    velocity_tolerance: 0.02          # relative slack of the velocity guard
    check_collisions: true            # fault on a colliding setpoint
