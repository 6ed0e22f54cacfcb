# Scenario realistic: Several at once: encoder, noise, velocity estimate, 1-period delays, friction, payload at 10 s, drift.
# Plant effects over config/paper.yaml (hyst_sim.config, docs/real-arm.md); every command
# takes it: hyst sim --config config/scenarios/realistic.yaml.
/**/plant:
  ros__parameters:
    encoder_resolution_rad: 0.0015339807878856412
    position_noise_std_rad: 0.0005
    velocity_from_position: true
    velocity_filter_time_constant_s: 0.005
    measurement_delay_periods: 1
    actuation_delay_periods: 1
    friction_coulomb_n_m: 0.5
    friction_viscous_n_m_s: 0.2
    payload_time_s: 10.0
    payload_mass_kg: 0.5
    hysteresis_drift: sine
    hysteresis_drift_fraction: 0.2
    hysteresis_drift_period_s: 10.0
