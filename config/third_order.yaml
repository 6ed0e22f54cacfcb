# A third-order plant of the class (2.1): the single-link arm driven through a motor with
# electrical dynamics (model arm_with_motor). Overrides config/paper.yaml where it differs.
/**/plant:
  ros__parameters:
    model: arm_with_motor
    initial_state: [0.5, 0.0, 0.0]
/**/controller:
  ros__parameters:
    gains_k: [10.0, 10.0, 10.0]
    gains_a: [1.0, 1.0, 1.0]
    control_gains_g: [1.0, 2.0, 2.0]   # 1, 1/M, 1/L
    rbf_points_per_dim: 3
