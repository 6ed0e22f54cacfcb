# Scenario payload_step: A 0.5 kg payload picked up at the tip at t = 10 s (M + 0.5 kg m^2, gravity torque + 4.9 sin q).
# Plant effects over config/paper.yaml (hyst_sim.config, docs/real-arm.md); every command
# takes it: hyst sim --config config/scenarios/payload_step.yaml.
/**/plant:
  ros__parameters:
    payload_time_s: 10.0
    payload_mass_kg: 0.5
