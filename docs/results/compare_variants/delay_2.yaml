# Scenario delay_2: The state measured 2 control period(s) late, no actuation delay (hyst compare variant).
/**/plant:
  ros__parameters:
    measurement_delay_periods: 2
