# Scenario delay_3: The state measured 3 control period(s) late, no actuation delay (hyst compare variant).
/**/plant:
  ros__parameters:
    measurement_delay_periods: 3
