# Scenario noise_x1.00: Gaussian noise 1.00 x that of config/scenarios/noise.yaml (hyst compare variant).
/**/plant:
  ros__parameters:
    position_noise_std_rad: 0.001
    velocity_noise_std_rad_s: 0.02
