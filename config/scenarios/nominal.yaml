# Scenario nominal: The paper's ideal plant: every effect off (the defaults of config/paper.yaml).
# Plant effects over config/paper.yaml (hyst_sim.config, docs/real-arm.md); every command
# takes it: hyst sim --config config/scenarios/nominal.yaml.
/**/plant:
  ros__parameters:
    encoder_resolution_rad: 0.0
