# Robot data that URDFs do not carry, for cp_ptp_planner.core.kinematics.RobotModel.load.
#
# Per robot (an example-robot-data name):
#   base_frame, tip_frame: default frames; a pose is "tip_frame expressed in base_frame".
#   joints:           the planned joints, in chain order (other joints are locked).
#   max_acceleration: rad/s^2 per joint. URDFs only give position, velocity and effort
#                     limits; the values below are realistic, documented choices.
#   max_jerk:         rad/s^3 per joint, for the jerk-limited PTP profile (ptp.profile
#                     jerk). URDFs carry no jerk either; each robot names its source.
#                     Where the maker publishes none, the value gives a 0.1 s ramp from
#                     0 to the acceleration limit (max_jerk = max_acceleration / 0.1 s):
#                     jerk then shapes the ramps visibly without slowing a move much.
#   home:             rad per joint: a default home configuration, inside the limits,
#                     elbow bent, away from singularities (test_core_kinematics checks
#                     its manipulability).
#   locked_positions: (optional) positions of the joints that are not planned.
#
# Position and velocity limits always come from the URDF.

# For URDFs loaded with RobotModel.from_urdf (no entry here) when no max_acceleration is
# given: 5 rad/s^2, the value ur_moveit_config uses for all UR joints, a safe middle for
# medium-size arms.
default_max_acceleration: 5.0
# ... and no max_jerk: 50 rad/s^3, a 0.1 s ramp to that acceleration.
default_max_jerk: 50.0

robots:
  ur5:
    # UR5 (CB-series URDF of example-robot-data). Universal Robots publishes no joint
    # acceleration limit (the arm is torque limited); ur_moveit_config's
    # joint_limits.yaml sets max_acceleration 5.0 rad/s^2 on every joint for time
    # parametrisation. URScript's movej default is 1.4 rad/s^2, so 5 is brisk but real.
    base_frame: base_link
    tip_frame: tool0
    joints: [shoulder_pan_joint, shoulder_lift_joint, elbow_joint,
             wrist_1_joint, wrist_2_joint, wrist_3_joint]
    max_acceleration: [5.0, 5.0, 5.0, 5.0, 5.0, 5.0]
    # No joint jerk limit is published by Universal Robots or set in ur_moveit_config
    # (MoveIt's Ruckig smoothing falls back to 20 rad/s^3 when none is given). 50 rad/s^3:
    # a 0.1 s ramp to the 5 rad/s^2 acceleration.
    max_jerk: [50.0, 50.0, 50.0, 50.0, 50.0, 50.0]
    # Upright "L" pose with the wrist bent: the usual UR home.
    home: [0.0, -1.5707963, 1.5707963, -1.5707963, -1.5707963, 0.0]
  ur3:
    # UR3: same source as the UR5 (ur_moveit_config: 5.0 rad/s^2 on every joint); the
    # UR3 is the lightest UR, so the same value is conservative. Jerk as the UR5 (none
    # published; a 0.1 s ramp to the acceleration).
    base_frame: base_link
    tip_frame: tool0
    joints: [shoulder_pan_joint, shoulder_lift_joint, elbow_joint,
             wrist_1_joint, wrist_2_joint, wrist_3_joint]
    max_acceleration: [5.0, 5.0, 5.0, 5.0, 5.0, 5.0]
    max_jerk: [50.0, 50.0, 50.0, 50.0, 50.0, 50.0]
    home: [0.0, -1.5707963, 1.5707963, -1.5707963, -1.5707963, 0.0]
  ur10:
    # UR10: ur_moveit_config uses 5.0 rad/s^2; the UR10's base, shoulder and elbow carry
    # an arm 1.4x as long as the UR5's with 330 Nm / 150 Nm joints, so they get 3.0 rad/s^2
    # (about the UR5's ratio of torque to inertia); the wrists keep 5.0.
    base_frame: base_link
    tip_frame: tool0
    joints: [shoulder_pan_joint, shoulder_lift_joint, elbow_joint,
             wrist_1_joint, wrist_2_joint, wrist_3_joint]
    max_acceleration: [3.0, 3.0, 3.0, 5.0, 5.0, 5.0]
    # No published jerk limit: a 0.1 s ramp to each joint's acceleration.
    max_jerk: [30.0, 30.0, 30.0, 50.0, 50.0, 50.0]
    home: [0.0, -1.5707963, 1.5707963, -1.5707963, -1.5707963, 0.0]
  panda:
    # Franka Emika Panda: joint acceleration limits of Franka's "Robot and interface
    # specifications" (FCI documentation): 15, 7.5, 10, 12.5, 15, 20, 20 rad/s^2.
    # Tip: panda_hand_tcp, the tool centre point between the fingertips (0.1034 m beyond
    # the flange panda_link8 / panda_hand); the fingers are locked (open 0 m).
    base_frame: panda_link0
    tip_frame: panda_hand_tcp
    joints: [panda_joint1, panda_joint2, panda_joint3, panda_joint4,
             panda_joint5, panda_joint6, panda_joint7]
    max_acceleration: [15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0]
    # Jerk: the same Franka specification lists 7500, 3750, 5000, 6250, 7500, 10000,
    # 10000 rad/s^3 (a command beyond them aborts the motion). At these values a ramp to
    # full acceleration takes 2 ms, so the double-S is almost a trapezoid.
    max_jerk: [7500.0, 3750.0, 5000.0, 6250.0, 7500.0, 10000.0, 10000.0]
    # Franka's "ready" pose.
    home: [0.0, -0.7853982, 0.0, -2.3561945, 0.0, 1.5707963, 0.7853982]
  xarm7:
    # UFACTORY xArm 7: the xArm SDK and controller accept joint accelerations up to
    # 20 rad/s^2 (set_joint_maxacc); half of that, 10 rad/s^2, is used here (the
    # controller's default joint acceleration is far lower, so 10 is a realistic maximum
    # for planned motion with payload).
    base_frame: link_base
    tip_frame: link_eef
    joints: [joint1, joint2, joint3, joint4, joint5, joint6, joint7]
    max_acceleration: [10.0, 10.0, 10.0, 10.0, 10.0, 10.0, 10.0]
    # The xArm SDK has a settable joint jerk (set_joint_jerk) but no maximum was found in
    # UFACTORY's documents: 100 rad/s^3, a 0.1 s ramp to the 10 rad/s^2 acceleration.
    max_jerk: [100.0, 100.0, 100.0, 100.0, 100.0, 100.0, 100.0]
    home: [0.0, -0.3, 0.0, 0.9, 0.0, 1.2, 0.0]
  z1:
    # Unitree Z1: Unitree publishes joint speeds (pi rad/s, as in the URDF) but no joint
    # acceleration; 10 rad/s^2 reaches full speed in 0.31 s, a moderate value for a 4 kg
    # arm with 30-60 Nm joints. Tip: gripperStator, the fixed gripper jaw frame
    # (0.051 m beyond link06); the moving jaw jointGripper is locked (closed, 0 rad).
    base_frame: link00
    tip_frame: gripperStator
    joints: [joint1, joint2, joint3, joint4, joint5, joint6]
    max_acceleration: [10.0, 10.0, 10.0, 10.0, 10.0, 10.0]
    # No published jerk limit: 100 rad/s^3, a 0.1 s ramp to the 10 rad/s^2 acceleration.
    max_jerk: [100.0, 100.0, 100.0, 100.0, 100.0, 100.0]
    home: [0.0, 1.0, -1.2, 0.2, 0.0, 0.0]
