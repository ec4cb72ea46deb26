# Statistics of a Monte-Carlo campaign (paper Sec. VI), partial while it runs.

std_msgs/Header header
string campaign_id
string mode                           # simulator | batch
float64 release_x                     # [m]
uint32 trials_requested
uint32 trials_done
uint32 trials_failed
float64 landing_mean                  # [m]
float64 landing_std                   # sample std (ddof 1) [m]
float64 landing_std_low               # 95% confidence interval of the std (chi-square) [m]
float64 landing_std_high              # [m]
bool model_sources                    # the model sources beyond the paper's two were perturbed
float64 predicted_landing_mean        # linearized: x_l + mean(mu_c) d x_l/d mu_c [m]
float64 predicted_landing_std         # linearized: sqrt(sigma^2 I_init^2 + var(mu_c) I_Co^2
                                      # + the budget variance of the model sources) [m]
bool predicted_std_inside             # predicted_landing_std lies in the 95% interval
float64 second_order_landing_mean     # with the second-order terms [m]
float64 second_order_landing_std      # with the second-order terms [m]
bool second_order_std_inside          # second_order_landing_std lies in the 95% interval
float64 landing_prediction_mean       # the cell's prediction: mu_c's response thrown by the
float64 landing_prediction_std        # model's plant, theta(0)'s expanded (throw_sim.
bool prediction_std_inside            # prediction); its std in the 95% interval
float64[] histogram_edges             # [m], one more than counts
uint32[] histogram_counts
bool complete
string message                        # why a campaign ended early
float64 target_x                      # the campaign's target x_l [m] (NaN: a fixed release_x)
float64 target_height                 # and its height y_l [m]
float64 aimed_x                       # the x its plan aimed at (aim.*: target less the bias) [m]
