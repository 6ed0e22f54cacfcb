# Scenario friction: Coulomb (smooth, 0.01 rad/s) and viscous friction at the joint.
# Plant effects over config/paper.yaml (hyst_sim.config, docs/real-arm.md); every command
# takes it: hyst sim --config config/scenarios/friction.yaml.
/**/plant:
  ros__parameters:
    friction_coulomb_n_m: 0.5
    friction_viscous_n_m_s: 0.2
