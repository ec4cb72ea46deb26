# A throw planned by throw_cell: feed-forward torques for the planar 3-DOF arm and the
# sensitivity of the landing point to model uncertainty (paper eqs 49, 54, 57, 58), the
# closed loop's under the joint servo below.

std_msgs/Header header

string objective                  # initial_angle | coulomb | combined | fixed
string flight                     # fixed: the task's parabola | free: chosen by the planner
float64 landing_x                 # target landing x_l [m]
float64 landing_height            # target landing height y_l [m]
float64[2] landing_velocity       # [vx, vy] of the ball at landing [m/s]
float64 landing_time              # t_l from the start of the throw [s]
float64 flight_time               # from release to landing [s]
string source                     # search: planned for this request | table: from the
                                  # planner node's plan table (its neighbours' throws)

# One point per sample (time step planner.sample_time, adjusted so release is a
# sample): joint positions, velocities, accelerations and the feed-forward torques
# in effort [Nm]. The release is the point at release.time; the points after it are
# the follow-through, braking the arm to rest at the last point.
trajectory_msgs/JointTrajectory trajectory
float64 braking_time                        # follow-through duration T_b [s]
float64[3] braking_peak_torque              # max |tau| per joint after the release [Nm]

# The same samples as flat arrays, joint j of sample i at [3 i + j], sample i at time
# i sample_time: what a program reads at once (a Python client converts 800 trajectory
# points in ~10 ms, these arrays in 0.2). A response to a compact PlanThrow request has
# only these (trajectory.points empty); the latched throw_plan topic has both.
float64 sample_time                         # [s]
float64[] positions                         # theta [rad]
float64[] velocities                        # theta_dot [rad/s]
float64[] accelerations                     # theta_ddot [rad/s^2]
float64[] efforts                           # feed-forward torques [Nm]

ReleaseState release
float64[3] start_joint_angles               # theta(0) [rad]
float64[3] initial_angle_sensitivity        # d x_l / d theta(0) [m/rad] (eq 49)
float64 initial_angle_index                 # I_init = ||d x_l / d theta(0)|| (eq 57)
float64 coulomb_sensitivity                 # d x_l / d mu_c [m/Nm] (eq 54), signed
float64 coulomb_index                       # I_Co = |d x_l / d mu_c| (eq 58)
float64 predicted_landing_std               # sqrt(sigma^2 I_init^2 + mu_c^2 I_Co^2) [m]
float64 second_order_landing_std            # with second-order terms, mu_c in [0, mu_c] [m]
float64 second_order_landing_shift          # and the landings' mean shift then [m]
float64 landing_prediction_std              # the cell's prediction, mu_c in [0, mu_c]: mu_c's
float64 landing_prediction_shift            # response thrown by the model's plant, theta(0)'s
                                            # expanded (throw_sim.prediction) [m]
float64 initial_angle_std                   # sigma used for the prediction [rad]
float64 coulomb_friction                    # mu_c used for the prediction [Nm]
float64[3] peak_torque                      # max |tau| per joint [Nm]

# Every model source with its std (parameters uncertainty.*): the linear landing
# variance it contributes (the nominal Coulomb friction: the shift it moves every
# landing by) and its share of the mean square error.
UncertaintySource[] uncertainty_budget
float64 budget_landing_std                  # the spread over all sources [m]
float64 budget_landing_shift                # the landings' shift [m]
float64 budget_rms_error                    # sqrt(shift^2 + std^2): the expected miss [m]

# The sweep over candidate release points (Fig. 6 and 7); empty for a fixed release.
float64[] sweep_release_x
bool[] sweep_feasible
float64[] sweep_initial_angle_index
float64[] sweep_coulomb_sensitivity

# The joint servo the sensitivities assume (controller.*): tau = effort + kp (q_d - q) +
# kd (q_dot_d - q_dot), updated controller_rate times a second, on the positions and
# velocities above. Empty gains: open loop (the paper's).
float64[] controller_kp                     # [Nm/rad] per joint
float64[] controller_kd                     # [Nms/rad] per joint
float64 controller_rate                     # [Hz]

builtin_interfaces/Duration planning_time
float64 aim_correction                      # the plan aims at landing_x + aim_correction:
                                            # the landings' mean error cancelled (aim.*) [m]
uint32 aim_throws                           # landings behind the correction (0: none)
