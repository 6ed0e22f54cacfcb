# Scenario delay_0: The state measured 0 control period(s) late, no actuation delay (hyst compare variant).
/**/plant:
  ros__parameters:
    measurement_delay_periods: 0
