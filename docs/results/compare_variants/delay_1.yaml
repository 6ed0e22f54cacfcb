# Scenario delay_1: The state measured 1 control period(s) late, no actuation delay (hyst compare variant).
/**/plant:
  ros__parameters:
    measurement_delay_periods: 1
