# How one trial's arm differs from the planner's model (the uncertainty.* sources beyond
# the paper's two). All zeros: the nominal arm.

float64[3] link_mass_offset          # added to arm.link_masses [kg]
float64[3] link_length_offset        # added to arm.link_lengths [m]
float64[3] viscous_friction_offset   # added to arm.viscous_friction [Nm s/rad]
float64[3] torque_gain               # k: the applied torque is (1 + k) tau + offset [-]
float64[3] torque_offset             # [Nm]
float64 payload_mass_offset          # added to arm.payload_mass [kg]
float64 release_delay                # the gripper opens this long after release_time [s];
                                     # negative: early
