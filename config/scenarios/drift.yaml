# Scenario drift: Hysteresis m, gamma and c drifting by +-20 % over a 10 s sine.
# Plant effects over config/paper.yaml (hyst_sim.config, docs/real-arm.md); every command
# takes it: hyst sim --config config/scenarios/drift.yaml.
/**/plant:
  ros__parameters:
    hysteresis_drift: sine
    hysteresis_drift_fraction: 0.2
    hysteresis_drift_period_s: 10.0
