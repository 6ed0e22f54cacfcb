# Scenario encoder: A 12-bit encoder: q measured to 2 pi / 4096 rad.
# Plant effects over config/paper.yaml (hyst_sim.config, docs/real-arm.md); every command
# takes it: hyst sim --config config/scenarios/encoder.yaml.
/**/plant:
  ros__parameters:
    encoder_resolution_rad: 0.0015339807878856412
