# A Franka Panda (example-robot-data's URDF) throwing in its x-z plane: panda_joint2, 4
# and 6 are the planar joints; joints 1, 3 and 5 are held at 0, joint 7 at pi/4 (the
# hand square to the plane) and the fingers closed. The robot stands on the floor (link0
# at z = 0); it throws towards +x. Limits are the URDF's: 87/87/12 Nm, 2.175/2.175/2.61
# rad/s, joint 4 within [-3.07, -0.07] and joint 6 within [-0.02, 3.75] rad.
# It runs a PD servo around each plan (controller.*): plans keep 10% of the torques for it.
# Reach: targets 0.4-0.85 m from the base, on the floor or in a bin up to 0.3 m; beyond,
# the joint velocity limits bind (the quintic motion from rest needs more than the Panda's
# joint speeds).
/**:
  ros__parameters:
    arm:
      description: package://example-robot-data/robots/panda_description/urdf/panda.urdf
      joints: [panda_joint2, panda_joint4, panda_joint6]
      locked_joints: [panda_joint1, panda_joint3, panda_joint5, panda_joint7,
                      panda_finger_joint1, panda_finger_joint2]
      locked_positions: [0.0, 0.0, 0.0, 0.785, 0.0, 0.0]
      tool_frame: panda_hand_tcp
      viscous_friction: [0.3, 0.3, 0.1]    # [Nms/rad]
      elbow_up: false
    cell:
      floor: true
      floor_height: 0.0
    task:
      landing_x: 0.7                       # [m]: 0.4-0.85 m reach
      landing_height: 0.0
      start_position: [0.3861, 0.5489]     # panda_hand_tcp at q = (-0.5, -2.0, 1.5)
      start_orientation: -2.7455
    controller:                            # joint_trajectory_controller, effort interface
      type: pd
      kp: [900.0, 300.0, 30.0]             # [Nm/rad]: ~30 rad/s on each joint's inertia
      kd: [60.0, 20.0, 2.0]                # [Nms/rad]: about critically damped
      rate: 1000.0                         # [Hz]: the Franka control interface
      torque_reserve: 0.1                  # plans keep 10% of each limit for the feedback
    uncertainty:                           # what the plans are robust to
      initial_angle_std: 0.005             # [rad] per joint
      coulomb_friction: 0.3                # mu_c [Nm] (a Panda's joint 6 has 12 Nm)
      viscous_friction_std: [0.03, 0.03, 0.01]   # [Nms/rad]: 10% of the arm's
      payload_mass_std: 0.0                # [kg]: no payload, the ball is massless
    planner:
      flight: free
      sweep_sample_time: 0.008             # [s] of a fixed-flight sweep: ~125 samples on a
                                           # 1 s motion, as the paper's arm's at 1 ms
      objective: combined
      torque_limits: [0.0, 0.0, 0.0]
      floor_clearance: 0.02
      free:
        motion_time_range: [0.25, 1.5]     # [s]: a heavy arm under its velocity limits
        flight_time_range: [0.3, 1.5]
        max_release_speed: 8.0
      table:
        landing_x_range: [0.4, 0.85]
        step: 0.05
