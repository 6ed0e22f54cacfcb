# Scenario delay_6: The state measured 6 control period(s) late, no actuation delay (hyst compare variant).
/**/plant:
  ros__parameters:
    measurement_delay_periods: 6
