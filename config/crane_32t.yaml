# The 32 t overhead travelling crane of Niu & Ouyang (2020), Table 1, plus the project's
# documented defaults for what the paper omits (marked "not in the paper").
# Every key is also a ROS parameter of brake_sim_node and a key for the CLI's --set.
# Drivetrain values are referred to the rope-drum axis, as in the paper; brake capacities
# are given on the high-speed shaft (drum-referred capacity = capacity_Nm * gear_ratio).

# --- operating point: hoisting the rated load at rated speed (as in scenario A) ---
motor_speed_rpm: 712.0        # n0, signed: + hoisting, - lowering (n_e = 712 rpm)
payload_mass_kg: 32816.0      # m_Q, rated load incl. hook
trolley_position_m: 11.305    # y_o3b: wheel O4 over the most unfavourable girder section
rope_length_m: 10.0           # l0 at the start of a run: the node hoists ~64 s before the
                              # upper limit switch (2 m); the scenario files use the paper's l0b = 2 m
girder_modes: 10              # n sine modes per girder

gravity_m_s2: 9.81

# --- node ---
publish_rate_hz: 1000.0
status_rate_hz: 10.0
record: true
record_dir: crane_brake_sim_runs   # relative to the node's working directory
record_max_size_mb: 0.0     # split a run's MCAP into files of at most this size (0: no limit)
record_max_duration_s: 0.0  # ... or of at most this much simulated time (0: no limit)
# the sensors a safety controller reads (crane_brake_sim/sensors; 0 = ideal)
sensors:
  seed: 1                     # the noise is reproducible
  motor_encoder:              # incremental encoder on J2
    counts_per_rev: 2048
    speed_window_s: 0.01      # speed from the counts in this window, as a drive computes it
    delay_s: 0.0
  drum_encoder:               # absolute encoder on the drum J5
    counts_per_rev: 8192
    speed_window_s: 0.02
    delay_s: 0.0
  load_cell:                  # strain-gauge pin in the rope anchor
    resolution_N: 10.0
    noise_N: 100.0            # 0.03 % of the rated load's weight
    lag_s: 0.008              # 20 Hz first-order filter
    delay_s: 0.0
  hook_position:              # rope-length (absolute) encoder
    resolution_m: 0.001
    noise_m: 0.0
    lag_s: 0.0
    delay_s: 0.0

# --- stops and the hoist drive (not in the paper; IEC 60204-1 stop categories) ---
stop_category: 0              # every stop (emergency stop, limit switch): 0 = power off at once and
                              # the brakes drop (the paper); 1 = controlled stop: the drive decelerates
                              # along drive.decel_rpm_per_s, the brakes drop at drive.brake_speed_rpm,
                              # power is removed once the brakes are set (t_bs + t_ba later);
                              # 2 = controlled stop, the drive decelerates to zero and keeps holding
drive:                        # PI speed loop on the motor speed (J2) with a torque limit
  speed_loop_bandwidth_rad_s: 20.0  # w_n of the loop on the rigid mechanism: Kp = 2 zeta w_n J,
  speed_loop_damping: 1.0           # Ki = w_n^2 J (J = all inertias + m_Q r^2, drum axis)
  torque_limit_Nm: 1200.0     # motor shaft, either direction: 2.0x the full-load hoisting torque (599 N m)
  accel_rpm_per_s: 712.0      # speed reference ramps: 1 s from standstill to n_e ...
  decel_rpm_per_s: 712.0      # ... and from n_e to standstill (also the category 1/2 stop)
  brake_speed_rpm: 20.0       # category 1: the brakes drop when |n| falls to this (2.8 % of n_e)
  torque_ramp_down_s: 0.2     # category 1: once the brakes are set (t_bs + t_ba after they drop) the
                              # drive ramps its torque to zero in this time (the load moves onto the
                              # brakes without a shock), then power is removed; 0: at once

# --- numerics (batch runs; the node samples at publish_rate_hz) ---
simulation:
  duration_s: 2.0             # fixed simulated time after the stop (sweeps, simulate(config));
                              # crane-brake-sim simulate runs until held + 1 s unless --duration
  pre_stop_s: 0.0             # steady motion recorded before the stop
  sample_rate_hz: 5000.0      # output samples
  event_step_s: 2.0e-4        # event-detection grid spacing (events are then located exactly)
  rope_length_tolerance: 1.0e-2  # rope stiffness k_w / (l + 2 l_d) refreshed when l + 2 l_d changes by 1 %

crane:
  girder:
    span_m: 27.0              # L
    mass_kg: 8875.0           # m_g, one girder
    second_moment_m4: 1.345e-2  # I_x
    youngs_modulus_Pa: 2.06e11  # E, structural steel (not in the paper)
    damping_ratio: 0.04       # xi_g -> c_g = 2 xi_g / omega_1 (stiffness-proportional)
  trolley:
    mass_kg: 12802.0          # m_T
    pitch_inertia_kgm2: 13459.0  # J_T
    wheelbase_m: 2.87         # b
    cog_offset_m: 1.56        # chi_T
    drum_offset_m: 1.66       # chi_d
  drivetrain:
    inertia_kgm2:             # drum-referred; J1 only matters with a brake on J1
      J2: 15686.0             # motor rotor
      J3: 3004.0              # coupling / floating shaft
      J4: 9211.0              # brake drum 4
      J5: 4185.0              # reducer + rope drum
      J6: 8544.0              # brake drum 6
    stiffness_Nm_per_rad:     # drum-referred, k_i between J_i and J_i+1
      k2: 5.038e9
      k3: 6.454e8
      k4: 1.606e9
      k5: 2.600e9
    damping_coefficient_s: 2.32e-4  # c_s (shaft damping c_s K_L)
    gear_ratio: 81.7          # i_g (not in the paper: 630 N m x 81.7 = M_blim 51,471 N m)
    efficiency: 0.89          # eta_L
    rated_speed_rpm: 712.0    # n_e
  rope:
    axial_stiffness_N: 1.566e8  # k_w, all falls
    damping_ratio: 0.01       # xi_w -> c_w = 2 xi_w sqrt(k_w m_Q (l0 + 2 l_d))
    drum_radius_m: 0.411      # R_d (not in the paper): 800 mm drum + 22 mm rope, calibrated to the
                              # paper's findings: with m_s = 3 and i_g = 81.7 the rated hoisting speed is
                              # 7.5 m/min and each brake holds 1.31x the full-load torque; the drum reversing
                              # before the brakes act at 0.25 n_e (Fig. 12) and the higher torque ranges for a
                              # shorter t_ba (Fig. 10) depend only on r i_g and appear from R_d ~0.396 m.
                              # The former default 0.336 m (650 mm drum) reproduces neither:
                              # scenarios/drum_radius_0336.yaml
    reeving: 3                # m_s
    groove_friction: 0.12     # mu (not in the paper: lubricated steel rope in steel groove)
    upper_limit_rope_length_m: 2.0   # limit switch (l0b of the paper's scenarios)
    lower_limit_rope_length_m: 43.0  # l00

brakes:
  brake4:
    body: J4
    capacity_Nm: 630.0        # high-speed side (M_blim = 51,471 N m on the drum)
    delay_s: 0.2              # t_bs
    ramp_s: 0.1               # t_ba
    failed: false
    capacity_factor: 1.0
  brake6:
    body: J6
    capacity_Nm: 630.0
    delay_s: 0.2
    ramp_s: 0.1
    failed: false
    capacity_factor: 1.0

# --- outcomes of a run (held / rope_slack / overload / runaway / load_dropped; README) ---
safety:
  overspeed_factor: 1.5       # runaway beyond 1.5 n_e at the drum (scenario B's stop itself reaches 1.23 n_e)
  max_rope_length_m: 45.0     # rope fully paid out: 2 m beyond the lower limit switch (43 m)
  ground_rope_length_m: 0.0   # rope length at which the load touches the ground (0: none above the rope's end)
  design_limits:
    shaft_torque_Nm: 1500.0   # every shaft, high-speed side: 2.5x the motor torque hoisting the rated load (599 N m)
    rope_force_N: 6.4e5       # 2x the rated rope force m_Q g = 321.9 kN
