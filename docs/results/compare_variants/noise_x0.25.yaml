# Scenario noise_x0.25: Gaussian noise 0.25 x that of config/scenarios/noise.yaml (hyst compare variant).
/**/plant:
  ros__parameters:
    position_noise_std_rad: 0.00025
    velocity_noise_std_rad_s: 0.005
