# Scenario delay: The state measured 2 control periods late, commands applied 1 period late.
# Plant effects over config/paper.yaml (hyst_sim.config, docs/real-arm.md); every command
# takes it: hyst sim --config config/scenarios/delay.yaml.
/**/plant:
  ros__parameters:
    measurement_delay_periods: 2
    actuation_delay_periods: 1
