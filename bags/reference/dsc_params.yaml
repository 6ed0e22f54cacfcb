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
    progress_log_period_s: 0.0
    command_limit: 100.0
    torque_limit_n_m: 200.0
    commander_node: ''
    lockstep_watch_period_s: 0.5
    lockstep_republish_after_s: 2.0
    realtime_thread: true
    realtime_priority: 40
    realtime_lock_memory: true
    realtime_max_catchup_steps: 50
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
    control_period_s: 0.001
    output_limit: 0.0
    joint_name: joint1
    state_timeout_s: 0.1
    safe_command: 0.0
    wait_for_subscribers: 2
    wait_for_state_subscribers: 1
    qos_depth: 1000
    command_limit: 100.0
    state_position_limit_rad: 100.0
    state_velocity_limit_rad_s: 1000.0
    state_max_jump_rad: 1.0
    internal_state_limit: 1000000.0
    realtime_thread: true
    realtime_priority: 50
    realtime_lock_memory: true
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
    run_params_file: bags/reference/dsc_params.yaml
    run_mode: lockstep
    qos_depth: 1000
    use_sim_time: true
