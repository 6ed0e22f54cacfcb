# The paper's example (section 4) and the project's defaults for what the paper leaves open.
# ROS 2 parameter-file form: `--ros-args --params-file config/paper.yaml` on a Jazzy machine;
# read directly by `hyst`. This file is the single source of default values: the nodes and
# tools take every default from here (other files in config/ override parts of it).
# Sections are keyed /**/plant, /**/controller: the node of that name in any namespace (a
# namespaced arm, `-r __ns:=/arm1`, gets them too), and `-p name:=value` still wins over them.
/**/plant:
  ros__parameters:
    model: single_link_arm
    inertia_kg_m2: 0.5          # M
    link_mass_kg: 1.0           # m_1
    link_length_m: 1.0          # l
    gravity_m_s2: 9.8           # g
    motor_inductance_h: 0.5     # arm_with_motor only
    motor_resistance_ohm: 1.0   # arm_with_motor only
    motor_back_emf_n_m_s: 0.2   # arm_with_motor only
    disturbance_amplitude: 1.0  # d_2 = sin t
    disturbance_frequency_rad_s: 1.0
    hysteresis_m: 1.0
    hysteresis_gamma: 4.125
    hysteresis_c: 0.432
    hysteresis_u0: 0.0
    hysteresis_v0: 0.0
    initial_state: [0.5, 0.0]   # zeta_1(0) rad, zeta_2(0) rad/s
    # What a real arm adds (docs/real-arm.md): all off, the paper's ideal plant.
    encoder_resolution_rad: 0.0
    position_noise_std_rad: 0.0
    velocity_noise_std_rad_s: 0.0
    noise_seed: 0
    velocity_from_position: false
    velocity_filter_time_constant_s: 0.0
    measurement_delay_periods: 0
    actuation_delay_periods: 0
    friction_coulomb_n_m: 0.0
    friction_viscous_n_m_s: 0.0
    friction_smoothing_rad_s: 0.01
    payload_time_s: 0.0
    payload_mass_kg: 0.0
    payload_inertia_kg_m2: 0.0
    hysteresis_drift: none
    hysteresis_drift_fraction: 0.0
    hysteresis_drift_period_s: 10.0
    joint_name: joint1
    physics_substeps: 10
    control_period_s: 0.001     # the one control period: /controller states the same
    mode: lockstep
    command_timeout_s: 0.05
    wait_for_subscribers: 0
    wait_for_clock_subscribers: 0
    qos_depth: 1000
    stop_after_steps: 0         # 0: run until stopped
    progress_log_period_s: 0.0  # 0: no progress log lines
    command_limit: 100.0        # |v| above: rejected (paper peak |v| 6.06)
    torque_limit_n_m: 200.0     # |u| it would give above: rejected (paper peak |u| 22.2)
    commander_node: ''          # lockstep: '' = publisher of the first valid command
    lockstep_watch_period_s: 0.5
    lockstep_republish_after_s: 2.0
    realtime_thread: true       # realtime: loop thread on absolute monotonic deadlines
    realtime_priority: 40       # SCHED_FIFO priority (0: do not ask); below the controller's
    realtime_lock_memory: true  # mlockall where permitted
    realtime_max_catchup_steps: 50
    realtime_commander_release_s: 0.5  # realtime: a silent commander is released after this
    realtime_input_depth: 10    # realtime: commands drained to the newest on every tick
    diagnostics_period_s: 1.0   # health on /diagnostics (0: none)

/**/controller:
  ros__parameters:
    method: command_filter
    gains_k: [10.0, 10.0]
    gains_a: [1.0, 1.0]
    adaptation_rho: 0.5
    adaptation_beta: 2.0
    control_gains_g: [1.0, 2.0]   # g_1 = 1, g_2 = 1/M
    hysteresis_gamma: 4.125
    filter_omega_n_rad_s: 50.0
    filter_tau: 0.9
    dsc_filter_time_constant_s: 0.02
    pid_kp: 18.0                  # method pid, hand-chosen: closed-loop poles near -7 rad/s
    pid_ki: 40.0                  #   (triple) for the nominal v -> acceleration gain
    pid_kd: 2.5                   #   g_2 gamma = 8.25, peak |u| 24 N m; tuned: docs/results
    rbf_grid_min: -2.0
    rbf_grid_max: 2.0
    rbf_points_per_dim: 5
    rbf_width: 1.0
    cross_term_sign: corrected
    reference_kind: sine
    reference_amplitudes_rad: [0.5]
    reference_frequencies_rad_s: [2.0]
    reference_phases_rad: [0.0]
    reference_offset_rad: 0.0
    reference_step_height_rad: 0.5
    reference_step_start_s: 1.0
    reference_step_rise_s: 0.5
    control_period_s: 0.001     # = /plant.control_period_s (hyst checks they agree)
    output_limit: 0.0             # 0: no limit
    joint_name: joint1
    state_timeout_s: 0.1
    time_source: realtime         # realtime | lockstep (hyst's lockstep plant) | ros_timer (/clock)
    state_age_from: stamp         # real time: age = now - header stamp (receipt: since arrival)
    lockstep_state_timeout_s: 1.0 # lockstep: no state for this long (wall time): said
    safe_command: 0.0
    wait_for_subscribers: 0
    wait_for_state_subscribers: 0
    qos_depth: 1000
    command_limit: 100.0          # |v| published never exceeds this
    reset_stop_count: 3           # resets within 1 s that stop control (0: never)
    state_position_limit_rad: 100.0
    state_velocity_limit_rad_s: 1000.0
    state_max_jump_rad: 1.0       # per sample
    internal_state_limit: 1000000.0  # beyond it (or non-finite): adaptive state reset
    realtime_thread: true         # real time: loop thread on absolute monotonic deadlines
    realtime_priority: 50         # SCHED_FIFO priority (0: do not ask)
    realtime_lock_memory: true    # mlockall where permitted
    realtime_input_depth: 10      # realtime: joint states drained to the newest on every tick
    diagnostics_period_s: 1.0     # health on /diagnostics (0: none)

/**/recorder:
  ros__parameters:
    output_dir: ''                # required: the bag directory to create (hyst run gives it)
    topics: []                    # required: 'name' or 'name:pkg/msg/Type' (hyst run gives them)
    best_effort_topics: []
    custom_data: []               # 'key=value' entries
    run_params_file: ''           # the run's parameter file: its run record goes into the bag
    run_mode: lockstep
    qos_depth: 1000
    expected_publishers: 0
    progress_period: 0.0          # 0: no progress log lines
    flush_interval_s: 1.0         # what a killed recorder loses at most
    live_port: 0                  # the live view's port (hyst run --live gives it); 0: none
    # What the live view passes on at most (messages per second of log time); the bag gets all.
    live_rate_limits:
      - joint_states=100
      - effort_controller/commands=100
      - controller/controller_state=100
      - plant/true_state=100
      - /clock=10
    live_wait_client_s: 0.0       # wait this long for a live client before recording

/experiment:
  ros__parameters:
    t_end_s: 20.0
    metric_window_start_s: 5.0
    metric_window_end_s: 20.0
    signal_bound: 1000.0
