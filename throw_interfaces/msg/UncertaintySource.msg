# One source of a throw's uncertainty budget: how much it moves the landing point.

string source        # initial_angle_1..3, coulomb_friction, link_mass_1..3, link_length_1..3,
                     # viscous_friction_1..3, torque_gain_1..3, torque_offset_1..3, payload_mass,
                     # release_delay
string label         # the source in the arm's own names, e.g. "mass of forearm_link"
float64 sensitivity  # d x_l / d p, in m per unit of the parameter
float64 std          # std of the parameter (mu_c itself for coulomb_friction, eq. 59)
float64 variance     # (sensitivity * std)^2 [m^2], linear prediction; 0 for a shift
float64 shift        # sensitivity * mu_c for coulomb_friction: every landing moved by it
                     # (a bias, not a spread) [m]; 0 for the others
float64 share        # (variance + shift^2) / the mean square error over all sources
