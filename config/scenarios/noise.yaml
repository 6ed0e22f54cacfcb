# Scenario noise: Gaussian noise on the measured q and dq.
# Plant effects over config/paper.yaml (hyst_sim.config, docs/real-arm.md); every command
# takes it: hyst sim --config config/scenarios/noise.yaml.
/**/plant:
  ros__parameters:
    position_noise_std_rad: 0.001
    velocity_noise_std_rad_s: 0.02
