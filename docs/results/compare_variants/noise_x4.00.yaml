# Scenario noise_x4.00: Gaussian noise 4.00 x that of config/scenarios/noise.yaml (hyst compare variant).
/**/plant:
  ros__parameters:
    position_noise_std_rad: 0.004
    velocity_noise_std_rad_s: 0.08
