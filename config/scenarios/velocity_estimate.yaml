# Scenario velocity_estimate: dq estimated from the 12-bit encoder by backward difference and a 5 ms filter.
# Plant effects over config/paper.yaml (hyst_sim.config, docs/real-arm.md); every command
# takes it: hyst sim --config config/scenarios/velocity_estimate.yaml.
/**/plant:
  ros__parameters:
    encoder_resolution_rad: 0.0015339807878856412
    velocity_from_position: true
    velocity_filter_time_constant_s: 0.005
