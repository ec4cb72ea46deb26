# A UR5 (example-robot-data's URDF) throwing in its x-z plane: shoulder_lift, elbow and
# wrist_1 are the planar joints; shoulder_pan, wrist_2 and wrist_3 are held at 0. The
# robot stands on the floor (its base plate at z = 0 of the root frame `base_link`); it
# throws towards +x. Limits are the URDF's: 150/150/28 Nm, 3.15/3.15/3.2 rad/s.
# It runs a PD servo around each plan (controller.*): plans keep 10% of the torques for it.
# Load after (or instead of) the cell's file: every parameter not set here keeps the
# default of config/throw_cell.yaml's schema.
# Reach: targets 0.4-0.85 m from the base, on the floor or in a bin up to 0.3 m; beyond,
# the joint velocity limits bind (the quintic motion from rest needs more than the UR5's
# joint speeds).
/**:
  ros__parameters:
    arm:
      description: package://example-robot-data/robots/ur_description/urdf/ur5_robot.urdf
      joints: [shoulder_lift_joint, elbow_joint, wrist_1_joint]
      locked_joints: [shoulder_pan_joint, wrist_2_joint, wrist_3_joint]
      locked_positions: [0.0, 0.0, 0.0]
      tool_frame: tool0
      viscous_friction: [0.5, 0.5, 0.2]    # [Nms/rad]; the URDF gives none
      elbow_up: true
    cell:
      floor: true
      floor_height: 0.0                    # [m]: the robot's base plate stands on it
    task:
      landing_x: 0.7                       # [m] from the base, along +x: 0.4-0.85 m reach
      landing_height: 0.0
      start_position: [-0.25, 0.55]        # tool0 in the x-z plane [m]
      start_orientation: 0.0               # bone wrist_1 -> tool0 pointing up
    controller:                            # joint_trajectory_controller, effort interface
      type: pd
      kp: [1600.0, 500.0, 150.0]           # [Nm/rad]: ~30 rad/s on each joint's inertia
      kd: [100.0, 30.0, 10.0]              # [Nms/rad]: about critically damped
      rate: 500.0                          # [Hz]: the UR's real-time interface
      torque_reserve: 0.1                  # plans keep 10% of each limit for the feedback
    uncertainty:                           # what the plans are robust to
      initial_angle_std: 0.005             # [rad] per joint
      coulomb_friction: 1.0                # mu_c [Nm] (the paper's)
      viscous_friction_std: [0.05, 0.05, 0.02]   # [Nms/rad]: 10% of the arm's
      payload_mass_std: 0.0                # [kg]: no payload, the ball is massless
    planner:
      flight: free
      sample_time: 0.002                   # [s]: a point for each of the UR's 500 Hz commands
      sweep_sample_time: 0.008             # [s] of a fixed-flight sweep: ~125 samples on a
                                           # 1 s motion, as the paper's arm's at 1 ms
      objective: combined
      torque_limits: [0.0, 0.0, 0.0]       # 0 = the URDF's effort limits
      floor_clearance: 0.02
      free:
        motion_time_range: [0.25, 1.5]     # [s]: a heavy arm under its velocity limits
        flight_time_range: [0.3, 1.5]
        max_release_speed: 8.0
      table:
        landing_x_range: [0.4, 0.85]
        step: 0.05
