/plant:
  ros__parameters:
    model: single_link_arm
    inertia_kg_m2: 0.5
    link_mass_kg: 1.0
    link_length_m: 1.0
    gravity_m_s2: 9.8
    motor_inductance_h: 0.5
    motor_resistance_ohm: 1.0
    motor_back_emf_n_m_s: 0.2
    disturbance_amplitude: 1.0
    disturbance_frequency_rad_s: 1.0
    hysteresis_m: 1.0
    hysteresis_gamma: 4.125
    hysteresis_c: 0.432
    hysteresis_u0: 0.0
    hysteresis_v0: 0.0
    initial_state:
    - 0.5
    - 0.0
    joint_name: joint1
    physics_substeps: 10
    control_period_s: 0.001
    mode: lockstep
    command_timeout_s: 0.05
    wait_for_subscribers: 2
    wait_for_clock_subscribers: 3
    qos_depth: 1000
    stop_after_steps: 20000
    progress_log_period_s: 0.5
/controller:
  ros__parameters:
    method: dsc
    gains_k:
    - 10.0
    - 10.0
    gains_a:
    - 1.0
    - 1.0
    adaptation_rho: 0.5
    adaptation_beta: 2.0
    control_gains_g:
    - 1.0
    - 2.0
    hysteresis_gamma: 4.125
    filter_omega_n_rad_s: 50.0
    filter_tau: 0.9
    dsc_filter_time_constant_s: 0.02
    rbf_grid_min: -2.0
    rbf_grid_max: 2.0
    rbf_points_per_dim: 5
    rbf_width: 1.0
    cross_term_sign: corrected
    reference_kind: sine
    reference_amplitudes_rad:
    - 0.5
    reference_frequencies_rad_s:
    - 2.0
    reference_phases_rad:
    - 0.0
    reference_offset_rad: 0.0
    reference_step_height_rad: 0.5
    reference_step_start_s: 1.0
    reference_step_rise_s: 0.5
    control_rate_hz: 1000.0
    output_limit: 0.0
    joint_name: joint1
    state_timeout_s: 0.1
    safe_command: 0.0
    wait_for_subscribers: 2
    wait_for_state_subscribers: 1
    qos_depth: 1000
    use_sim_time: true
/experiment:
  ros__parameters:
    t_end_s: 20.0
    metric_window_start_s: 5.0
    metric_window_end_s: 20.0
    signal_bound: 1000.0
/recorder:
  ros__parameters:
    output_dir: bags/reference/dsc
    topics:
    - /joint_states:sensor_msgs/msg/JointState
    - /effort_controller/commands:std_msgs/msg/Float64MultiArray
    - /controller/controller_state:std_msgs/msg/Float64MultiArray
    - /clock:rosgraph_msgs/msg/Clock
    custom_data_json: '{"hyst.params_yaml": "/plant:\n  ros__parameters:\n    model:
      single_link_arm\n    inertia_kg_m2: 0.5\n    link_mass_kg: 1.0\n    link_length_m:
      1.0\n    gravity_m_s2: 9.8\n    motor_inductance_h: 0.5\n    motor_resistance_ohm:
      1.0\n    motor_back_emf_n_m_s: 0.2\n    disturbance_amplitude: 1.0\n    disturbance_frequency_rad_s:
      1.0\n    hysteresis_m: 1.0\n    hysteresis_gamma: 4.125\n    hysteresis_c: 0.432\n    hysteresis_u0:
      0.0\n    hysteresis_v0: 0.0\n    initial_state:\n    - 0.5\n    - 0.0\n    joint_name:
      joint1\n    physics_substeps: 10\n    control_period_s: 0.001\n    mode: lockstep\n    command_timeout_s:
      0.05\n    wait_for_subscribers: 0\n    wait_for_clock_subscribers: 0\n    qos_depth:
      1000\n    stop_after_steps: 0\n    progress_log_period_s: 0.0\n/controller:\n  ros__parameters:\n    method:
      dsc\n    gains_k:\n    - 10.0\n    - 10.0\n    gains_a:\n    - 1.0\n    - 1.0\n    adaptation_rho:
      0.5\n    adaptation_beta: 2.0\n    control_gains_g:\n    - 1.0\n    - 2.0\n    hysteresis_gamma:
      4.125\n    filter_omega_n_rad_s: 50.0\n    filter_tau: 0.9\n    dsc_filter_time_constant_s:
      0.02\n    rbf_grid_min: -2.0\n    rbf_grid_max: 2.0\n    rbf_points_per_dim:
      5\n    rbf_width: 1.0\n    cross_term_sign: corrected\n    reference_kind: sine\n    reference_amplitudes_rad:\n    -
      0.5\n    reference_frequencies_rad_s:\n    - 2.0\n    reference_phases_rad:\n    -
      0.0\n    reference_offset_rad: 0.0\n    reference_step_height_rad: 0.5\n    reference_step_start_s:
      1.0\n    reference_step_rise_s: 0.5\n    control_rate_hz: 1000.0\n    output_limit:
      0.0\n    joint_name: joint1\n    state_timeout_s: 0.1\n    safe_command: 0.0\n    wait_for_subscribers:
      0\n    wait_for_state_subscribers: 0\n    qos_depth: 1000\n/experiment:\n  ros__parameters:\n    t_end_s:
      20.0\n    metric_window_start_s: 5.0\n    metric_window_end_s: 20.0\n    signal_bound:
      1000.0\n", "hyst.mode": "lockstep", "hyst.version": "0.1.0", "hyst.method":
      "dsc"}'
    qos_depth: 1000
    use_sim_time: true
