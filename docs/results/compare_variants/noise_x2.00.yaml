# Scenario noise_x2.00: Gaussian noise 2.00 x that of config/scenarios/noise.yaml (hyst compare variant).
/**/plant:
  ros__parameters:
    position_noise_std_rad: 0.002
    velocity_noise_std_rad_s: 0.04
