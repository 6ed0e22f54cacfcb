rosbag2_bagfile_information:
  version: 9
  storage_identifier: mcap
  duration:
    nanoseconds: 20000000000
  starting_time:
    nanoseconds_since_epoch: 0
  message_count: 80005
  topics_with_message_count:
  - topic_metadata:
      name: /joint_states
      type: sensor_msgs/msg/JointState
      serialization_format: cdr
      offered_qos_profiles:
      - history: unknown
        depth: 0
        reliability: reliable
        durability: volatile
        deadline:
          sec: 9223372036
          nsec: 854775807
        lifespan:
          sec: 9223372036
          nsec: 854775807
        liveliness: automatic
        liveliness_lease_duration:
          sec: 9223372036
          nsec: 854775807
        avoid_ros_namespace_conventions: false
      type_description_hash: RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e
    message_count: 20001
  - topic_metadata:
      name: /effort_controller/commands
      type: std_msgs/msg/Float64MultiArray
      serialization_format: cdr
      offered_qos_profiles:
      - history: unknown
        depth: 0
        reliability: reliable
        durability: volatile
        deadline:
          sec: 9223372036
          nsec: 854775807
        lifespan:
          sec: 9223372036
          nsec: 854775807
        liveliness: automatic
        liveliness_lease_duration:
          sec: 9223372036
          nsec: 854775807
        avoid_ros_namespace_conventions: false
      type_description_hash: RIHS01_1025ddc6b9552d191f89ef1a8d2f60f3d373e28b283d8891ddcc974e8c55397f
    message_count: 20002
  - topic_metadata:
      name: /controller/controller_state
      type: std_msgs/msg/Float64MultiArray
      serialization_format: cdr
      offered_qos_profiles:
      - history: unknown
        depth: 0
        reliability: reliable
        durability: volatile
        deadline:
          sec: 9223372036
          nsec: 854775807
        lifespan:
          sec: 9223372036
          nsec: 854775807
        liveliness: automatic
        liveliness_lease_duration:
          sec: 9223372036
          nsec: 854775807
        avoid_ros_namespace_conventions: false
      type_description_hash: RIHS01_1025ddc6b9552d191f89ef1a8d2f60f3d373e28b283d8891ddcc974e8c55397f
    message_count: 20001
  - topic_metadata:
      name: /clock
      type: rosgraph_msgs/msg/Clock
      serialization_format: cdr
      offered_qos_profiles:
      - history: unknown
        depth: 0
        reliability: reliable
        durability: volatile
        deadline:
          sec: 9223372036
          nsec: 854775807
        lifespan:
          sec: 9223372036
          nsec: 854775807
        liveliness: automatic
        liveliness_lease_duration:
          sec: 9223372036
          nsec: 854775807
        avoid_ros_namespace_conventions: false
      type_description_hash: RIHS01_692f7a66e93a3c83e71765d033b60349ba68023a8c689a79e48078bcb5c58564
    message_count: 20001
  compression_format: ''
  compression_mode: ''
  relative_file_paths:
  - dsc_0.mcap
  files:
  - path: dsc_0.mcap
    duration:
      nanoseconds: 20000000000
    starting_time:
      nanoseconds_since_epoch: 0
    message_count: 80005
  custom_data:
    hyst.params_yaml: "/plant:\n  ros__parameters:\n    model: single_link_arm\n \
      \   inertia_kg_m2: 0.5\n    link_mass_kg: 1.0\n    link_length_m: 1.0\n    gravity_m_s2:\
      \ 9.8\n    motor_inductance_h: 0.5\n    motor_resistance_ohm: 1.0\n    motor_back_emf_n_m_s:\
      \ 0.2\n    disturbance_amplitude: 1.0\n    disturbance_frequency_rad_s: 1.0\n\
      \    hysteresis_m: 1.0\n    hysteresis_gamma: 4.125\n    hysteresis_c: 0.432\n\
      \    hysteresis_u0: 0.0\n    hysteresis_v0: 0.0\n    initial_state:\n    - 0.5\n\
      \    - 0.0\n    joint_name: joint1\n    physics_substeps: 10\n    control_period_s:\
      \ 0.001\n    mode: lockstep\n    command_timeout_s: 0.05\n    wait_for_subscribers:\
      \ 2\n    wait_for_clock_subscribers: 3\n    qos_depth: 1000\n    stop_after_steps:\
      \ 20000\n    progress_log_period_s: 0.0\n    command_limit: 100.0\n    torque_limit_n_m:\
      \ 200.0\n    commander_node: ''\n    lockstep_watch_period_s: 0.5\n    lockstep_republish_after_s:\
      \ 2.0\n    realtime_thread: true\n    realtime_priority: 40\n    realtime_lock_memory:\
      \ true\n    realtime_max_catchup_steps: 50\n/controller:\n  ros__parameters:\n\
      \    method: dsc\n    gains_k:\n    - 10.0\n    - 10.0\n    gains_a:\n    -\
      \ 1.0\n    - 1.0\n    adaptation_rho: 0.5\n    adaptation_beta: 2.0\n    control_gains_g:\n\
      \    - 1.0\n    - 2.0\n    hysteresis_gamma: 4.125\n    filter_omega_n_rad_s:\
      \ 50.0\n    filter_tau: 0.9\n    dsc_filter_time_constant_s: 0.02\n    rbf_grid_min:\
      \ -2.0\n    rbf_grid_max: 2.0\n    rbf_points_per_dim: 5\n    rbf_width: 1.0\n\
      \    cross_term_sign: corrected\n    reference_kind: sine\n    reference_amplitudes_rad:\n\
      \    - 0.5\n    reference_frequencies_rad_s:\n    - 2.0\n    reference_phases_rad:\n\
      \    - 0.0\n    reference_offset_rad: 0.0\n    reference_step_height_rad: 0.5\n\
      \    reference_step_start_s: 1.0\n    reference_step_rise_s: 0.5\n    control_period_s:\
      \ 0.001\n    output_limit: 0.0\n    joint_name: joint1\n    state_timeout_s:\
      \ 0.1\n    safe_command: 0.0\n    wait_for_subscribers: 2\n    wait_for_state_subscribers:\
      \ 1\n    qos_depth: 1000\n    command_limit: 100.0\n    state_position_limit_rad:\
      \ 100.0\n    state_velocity_limit_rad_s: 1000.0\n    state_max_jump_rad: 1.0\n\
      \    internal_state_limit: 1000000.0\n    realtime_thread: true\n    realtime_priority:\
      \ 50\n    realtime_lock_memory: true\n/experiment:\n  ros__parameters:\n   \
      \ t_end_s: 20.0\n    metric_window_start_s: 5.0\n    metric_window_end_s: 20.0\n\
      \    signal_bound: 1000.0\n"
    hyst.mode: lockstep
    hyst.version: 0.1.0
    hyst.method: dsc
  ros_distro: jazzy
