# An overlay for every-source campaigns of the paper's arm (throw-cell ... --params-file
# config/throw_cell.yaml --params-file config/massless_ball.yaml --model-sources): its
# ball is massless (arm.payload_mass 0), where a payload std would draw negative masses.
/**:
  ros__parameters:
    uncertainty:
      payload_mass_std: 0.0                # [kg]
