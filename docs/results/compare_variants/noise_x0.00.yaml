# Scenario noise_x0.00: Gaussian noise 0.00 x that of config/scenarios/noise.yaml (hyst compare variant).
/**/plant:
  ros__parameters:
    position_noise_std_rad: 0.0
    velocity_noise_std_rad_s: 0.0
