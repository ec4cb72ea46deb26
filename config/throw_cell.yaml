# throw_cell parameters: the paper's arm (Table I), task (eqs 55, 56) and search
# range (Sec. V-B). Read by the `throw-cell` CLI and by every node of the suite.
# A plan chooses its whole flight (planner.flight: free) within planner.torque_limits;
# the paper's mode is `flight: fixed` with `torque_limits: [0.0, 0.0, 0.0]` (its
# parabola, no limits), which `throw-cell demo` sets for the paper's reproduction.
# Doubles need a decimal point (ROS 2 parameter types are strict).
/**:
  ros__parameters:
    arm:
      link_lengths: [1.0, 1.0, 0.2]        # [m]
      link_masses: [0.5, 0.5, 0.4]         # [kg]
      viscous_friction: [1.0, 1.0, 1.0]    # [Nms/rad]
      gravity: 9.81                        # [m/s^2]
      mass_model: uniform_rod              # uniform_rod | point_mass
      elbow_up: true                       # IK branch theta2 > 0
      joints: [joint1, joint2, joint3]     # names in JointState and JointTrajectory
      description: ""                      # a URDF (config/ur5.yaml, panda.yaml); "" = the paper's arm
      locked_joints: [""]                  # with a description: every other joint ([""] = none)
      locked_positions: [0.0]              # ... held there [rad or m]
      tool_frame: tool0                    # with a description: where the ball leaves
      position_limits: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]  # [lower, upper] x 3 [rad]; equal = the URDF's
      velocity_limits: [0.0, 0.0, 0.0]     # [rad/s]; 0 = the URDF's (none for the paper's arm)
      payload_mass: 0.0                    # carried at the end-effector [kg]; the ball is massless
      # The actuators and joint friction as known (throw-cell identify finds them): a
      # command tau applies (1 + k) tau + o - mu sign(theta_dot); plans compensate them.
      torque_gain: [0.0, 0.0, 0.0]         # k
      torque_offset: [0.0, 0.0, 0.0]       # o [Nm], in the robot's joint values
      coulomb_friction: [0.0, 0.0, 0.0]    # mu [Nm] (eq. 50)
    cell:
      floor: true                          # every joint axis and the tool stay above it
      floor_height: 0.0                    # [m], the landing plane
    task:
      landing_x: 5.0                       # x_l [m]
      landing_velocity: [2.0, -12.0]       # [vx, vy] at landing [m/s]
      landing_time: 2.5                    # t_l [s] (fixed flight)
      landing_height: 0.0                  # y_l [m]: 0 = the floor, or a bin's height
      start_position: [0.0, 0.5]           # x_e(0) [m]
      start_orientation: 0.0               # phi_e(0), from the vertical [rad]
    planner:
      sample_time: 0.001                   # Delta T [s]
      sweep_sample_time: 0.0               # [s] of a fixed-flight sweep, 0 = sample_time
      release_x_range: [0.104, 0.47]       # [m]
      sweep_step: 0.002                    # [m]
      refine_tolerance: 1.0e-06            # [m]
      objective: initial_angle             # initial_angle | coulomb | combined
      torque_limits: [100.0, 100.0, 20.0]  # [Nm], 0 = no limit (described arm: the URDF's)
      floor_clearance: 0.02                # [m] above cell.floor_height
      flight: free                         # free (the planner chooses) | fixed (the paper's)
      braking_time_range: [0.1, 1.5]       # follow-through to rest after the release [s]
      free:                                # the free-flight search's bounds
        motion_time_range: [0.08, 0.6]     # t_r [s]
        flight_time_range: [0.2, 2.0]      # release to landing [s]
        max_release_speed: 15.0            # [m/s]
        singularity_margin: 0.1            # smallest |sin theta_2| on the way
        refine_starts: 3                   # grid throws refined with SLSQP
        prediction_evaluations: 100        # then Nelder-Mead on the plant's prediction (0: off)
      table:                               # planner_node's plan table (node parameter plan_table)
        landing_x_range: [3.0, 7.0]        # targets x_l [m] at task.landing_height
        step: 0.25                         # [m]
        split: true                        # entries added where a request would refine
    uncertainty:
      initial_angle_std: 0.005             # sigma [rad]
      coulomb_friction: 1.0                # mu_c [Nm]
      # The arm's other model errors, in every plan's uncertainty budget and in the
      # combined objective; a campaign perturbs them with model_sources:
      link_mass_std: [0.01, 0.01, 0.008]   # [kg], 2% of Table I
      link_length_std: [0.001, 0.001, 0.001]  # [m]
      viscous_friction_std: [0.1, 0.1, 0.1]   # [Nms/rad], 10%
      torque_gain_std: [0.01, 0.01, 0.01]  # applied = (1 + k) commanded, 1%
      torque_offset_std: [0.05, 0.05, 0.05]   # [Nm]
      payload_mass_std: 0.005              # [kg]
      release_delay_std: 0.001             # the gripper lets go this late or early [s]
    aim:
      from_landings: false                 # aim each target less its campaigns' mean error
      window: 1000                         # the latest landings per target it is taken over
    controller:                            # the joint servo around the plan
      type: open_loop                      # the paper's; pd: plus kp e + kd e_dot per joint
      kp: [0.0, 0.0, 0.0]                  # [Nm/rad]
      kd: [0.0, 0.0, 0.0]                  # [Nms/rad]
      rate: 1000.0                         # [Hz], the command held in between
      torque_reserve: 0.1                  # pd: the share of each limit left to feedback
    simulation:
      substeps: 4                          # RK4 steps per torque sample (1: landings 2.4 mm off at 2 m)
    # The emulated robot: how the simulated arm differs from the model above (the
    # planner does not know). Zeros: the model's arm. Identify it from recorded throws:
    # throw-cell identify BAG... --out arm.yaml
    plant:
      link_mass_offset: [0.0, 0.0, 0.0]         # [kg]
      link_length_offset: [0.0, 0.0, 0.0]       # [m]
      viscous_friction_offset: [0.0, 0.0, 0.0]  # [Nm s/rad]
      torque_gain: [0.0, 0.0, 0.0]              # applied = (1 + k) commanded + offset
      torque_offset: [0.0, 0.0, 0.0]            # [Nm]
      payload_mass_offset: 0.0                  # [kg]
      coulomb_friction: [0.0, 0.0, 0.0]         # [Nm] per joint (eq. 50)
      release_delay: 0.0                        # [s] mean, after the planned release
      release_delay_jitter: 0.0                 # [s] std from throw to throw
      seed: 0                                   # of the jitter
    montecarlo:
      trials: 2000
      seed: 0

# Node-specific parameters (the values shown are the defaults).
planner_node:
  ros__parameters:
    frame_id: base_link
    service_introspection: contents     # off | metadata | contents
    plan_table: true                    # plan targets in planner.table.* from a table
    table_cache_dir: ""                 # "": $ROS_HOME/throw_cell/plan_tables (~/.ros/...)
simulator_node:
  ros__parameters:
    frame_id: base_link
    joint_state_stride: 1               # joint_states every N samples of a throw
    idle_rate: 2.0                      # [Hz] while idle
    ball_rate: 50.0                     # [Hz] of simulated flight
    marker_stride: 10
    publish_clock: false
    result_timeout: 3                   # [s] a finished throw's result is kept
    status_timeout: 0.5                 # [s] a finished throw is listed in status messages
    match_timeout: 1.0                  # [s] wait for writers to match new readers
    real_time_factor: 0.0               # 0: as fast as possible, 1: wall-clock pace
monte_carlo_node:
  ros__parameters:
    simulators: [simulator_node]
    output_dir: results/montecarlo
    recorder: recorder_node
    max_trials: 1000000
    batch_chunk: 500
    histogram_bins: 40
    server_timeout: 5.0                 # [s]
    recorder_stop_timeout: 15.0         # [s] above the recorder's max_settle_time
    goals_per_simulator: 2              # goals sent ahead to each simulator
    trials_per_goal: 25                 # trials in each goal (a simulator's execute_trials)
    simulator_timeout: 3.0              # [s] of silence before a simulator's trials move
recorder_node:
  ros__parameters:
    topics: [/joint_states, /ball, /landing, /throw_plan, /monte_carlo_statistics,
             /plan_throw/_service_event]
    output_dir: results/bags
    autostart: false
    discovery_period: 0.2               # [s]
    match_timeout: 2.0                  # [s]
    settle_time: 0.2                    # [s] of quiet after a stop began, then it closes the bag
    max_settle_time: 10.0               # [s] a stop waits at most this long for quiet
    shutdown_grace: 1.0                 # [s] Ctrl-C/SIGTERM still writes what arrives
    drain_period: 0.005                 # [s] the streams are taken this often
    flush_period: 0.5                   # [s] to disk; what a SIGKILL can lose
