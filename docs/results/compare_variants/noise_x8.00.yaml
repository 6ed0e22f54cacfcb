# Scenario noise_x8.00: Gaussian noise 8.00 x that of config/scenarios/noise.yaml (hyst compare variant).
/**/plant:
  ros__parameters:
    position_noise_std_rad: 0.008
    velocity_noise_std_rad_s: 0.16
