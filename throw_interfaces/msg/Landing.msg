# One simulated throw: where the ball landed and what was perturbed.

std_msgs/Header header                # stamp: simulated time of landing; frame_id: base frame
uint64 trial_id
bool success                          # false: the trial failed (diverged, released underground)
string message                        # why it failed
float64 landing_x                     # x where the ball descends through the landing height [m]
float64 landing_height                # y of the landing [m] (0: the floor)
float64 flight_time                   # from release to landing [s]
geometry_msgs/Point release_position  # [m]
geometry_msgs/Vector3 release_velocity  # [m/s]
float64[3] initial_offset             # theta(0) - nominal theta(0) [rad] (eq. 59)
float64 coulomb_friction              # mu_c applied [Nm] (eq. 50)
ModelPerturbation model               # the simulated arm's other errors
float64 planned_release_time          # the release the throw was commanded with, after its
                                      # first sample [s] (the gripper's delay: the ball's
                                      # first point's stamp minus the throw's start, less this)
