# railmr parameters: the one source of truth (ROS 2 params-file format).
# Every node takes this file with `--ros-args --params-file FILE`; the ROS-free cores
# and the in-process engine read the same file. SI units unless a key's name says
# otherwise (Table 2 of the paper is in mm, N, s and is kept in those units, named so).
# Decisions on the printed paper's errors: docs/errata.md.
/**:
  ros__parameters:
    simulation:
      control_period_s: 0.001      # 1 kHz control and sample period (section 5)
      duration_s: 10.0             # total simulation time (section 5)
      warmup_s: 5.0                # run-in before t = 0, not recorded (stationary statistics; 0 = start at rest as the paper; errata E6)
      speed_kmh: 300.0             # V, Table A1
      seed: 1

    vehicle:                       # Table A1 (values "double of" = per bogie / per wheelset pair)
      m_w: 1750.0                  # kg, wheelset mass
      j_wz: 1400.0                 # kg m^2, wheelset yaw inertia
      wheel_load_w: 1.117e+5        # N, load per wheelset (W)
      m_t: 3296.0                  # kg, bogie mass
      j_tz: 2100.0                 # kg m^2, bogie yaw inertia
      j_tx: 1900.0                 # kg m^2, bogie roll inertia
      m_c: 32000.0                 # kg, car-body mass
      j_cz: 2.24e+6                 # kg m^2, car-body yaw inertia
      j_cx: 75000.0                # kg m^2, car-body roll inertia
      k1x: 2.9e+7                   # N/m
      k1y: 1.5e+7                   # N/m
      k1z: 1.33e+6                  # N/m
      c1x: 0.0                     # N s/m
      c1y: 0.0                     # N s/m
      c1z: 3.0e+4                   # N s/m
      k2x: 3.4e+5                   # N/m
      k2y: 3.5e+5                   # N/m
      k2z: 6.8e+5                   # N/m
      c2x: 5.0e+5                   # N s/m
      c2y: 5.2e+4                   # N s/m, both passive lateral dampers of a bogie (2 x 26,000, section 5)
      c2z: 1.6e+5                   # N s/m
      h1: 0.763                    # m
      h2: 0.78                     # m
      h3: 0.0245                   # m
      h4: -0.2085                  # m
      h5: 0.2175                   # m
      l: 9.0                       # m, half bogie-centre spacing
      l1: 1.25                     # m, half wheelbase
      b: 0.7465                    # m, half contact distance
      b1: 1.0                      # m
      b2: 1.0                      # m
      b3: 1.0                      # m
      r0: 0.4575                   # m
      f11: 1.12e+7                  # N, longitudinal creep coefficient
      f22: 9.98e+6                  # N, lateral creep coefficient
      lambda_e: 0.05               # effective conicity
      sigma: 0.05                  # wheelset roll coefficient
      yaw_gravity_sign: destabilising   # eq (10) erratum E3: destabilising | as_printed
      bogie_roll_c1y_sign: symmetric    # eq (6) erratum E2: symmetric | as_printed

    track:                         # eqs (14)-(18)
      # The track (erratum E4; docs/track.md):
      #   german_high_interference: the German high-speed spectrum, high-interference class:
      #       Omega_c=0.8246, Omega_r=0.0206, Omega_s=0.4380 rad/m, A_a=6.125e-7, A_v=10.80e-7 m^2 rad/m
      #       (the set the paper's Table A1 means; the default)
      #   german_low_interference:  the low-interference class: same wavenumbers, A_a=2.119e-7, A_v=4.032e-7
      #   as_printed:               Table A1's values exactly as printed
      #   measured:                 the CSV of measured_file (distance vs alignment and cross-level)
      # (the old key `constants: german_low_interference` still works, with a warning: it named this
      # same high-interference set)
      spectrum: german_high_interference
      measured_file: ""            # track.spectrum = measured: a CSV file (format: docs/track.md)
      # How the one-sided PSD of eqs (15)-(16) enters the random-phase generator (erratum E5):
      #   one_sided_as_two_sided: the one-sided density used as if two-sided (variance x2; the
      #                           reading that reproduces Table 3)
      #   one_sided:              textbook (two-sided = one-sided / 2)
      psd_convention: one_sided_as_two_sided
      wavenumber_min_rad_m: 0.01   # lowest generated spatial frequency (rad/m)
      wavenumber_max_rad_m: 30.0   # highest generated spatial frequency (rad/m)
      include_cross_level: true

    sensors:                       # the plant's four lateral accelerometers (Fig. 23; positions: docs/ros_graph.md)
      noise_m_s2: 0.0              # white noise, RMS per sample (seeded from simulation.seed); 0 = ideal
      bias_m_s2: 0.0               # constant offset of every accelerometer

    comfort:                       # ride-comfort indices of the studies (EN 12299 C_Cy, Sperling Wz; docs/comfort.md)
      floor_height_m: -0.5         # floor height above the car-body centre of gravity (below: negative; assumption)
      pre_roll_s: 5.0              # filters start on the run's first seconds mirrored (no start-up transient)
      cc_step_s: 1.0               # running 5 s continuous comfort evaluated every cc_step_s

    loop:                          # the semi-active loop (sections 4.1, 5); timing: docs/ros_graph.md
      sensing_delay_s: 0.025       # accelerometers -> controllers (on the topics: the sensor-delay relay)
      actuation_delay_s: 0.025     # current command -> damper force; total 50 ms as in section 5, each
                                   # rounded to whole control periods
      actuation_delay_at: mr_damper  # who holds the command for it: mr_damper (the virtual damper, or a
                                   # bench driver with its own delay) | damper_controller (a bench whose
                                   # driver acts at once: commands go out stamped with the step they act at)

    damper:                        # modified Bouc-Wen, eqs (19)-(23), Table 2 (paper units: mm, N, s)
      c0a_n_s_per_mm: 8.4
      c0b_n_s_per_mm_per_a: 11.23
      alpha_a_n_per_mm: 40.0
      alpha_b_n_per_mm_per_a: 2036.8
      alpha_c_n_per_mm_per_a2: -535.95
      c1_n_s_per_mm: 91.6
      beta_per_mm2: 0.15
      gamma_per_mm2: 0.15
      a_bw: 4.5
      n_bw: 2.0
      current_min_a: 0.0
      current_max_a: 1.2
      driver_time_constant_s: 0.0  # first-order current-driver lag (0 = ideal driver)
      dampers_per_bogie: 1         # MR dampers in parallel at each bogie, one current (forces per bogie; docs/damper.md)

    velocity_estimator:            # piston velocity from the accelerometers only (section 4.3)
      cutoff_hz: 0.05              # H(s) = s/(s+wc)^2 (order 2, drift free) or 1/(s+wc) (order 1)
      order: 2
      max_abs_accel_m_s2: 200.0    # finite accelerometer samples are clipped to this
      max_abs_velocity_m_s: 5.0    # and the estimate to this
      observer_noise_m_s2: 0.01    # velocity_source observer: Kalman filter's accelerometer noise (docs/controller.md O1)
      observer_track_scale: 1.0    # velocity_source observer: scale of the track-PSD process noise
      observer_bias_rate_m_s2: 0.0 # velocity_source observer: random-walk intensity of one bias state per accelerometer (m/s^2/sqrt(s); 0 = none)

    damper_controller:             # limiter (eq 38) + inverse model (section 4.3)
      inverse: anfis               # anfis (the paper) | exact (algebraic inverse of eqs 19-23)
      velocity_source: estimate    # estimate (accelerometers) | measured (true piston velocity) | observer (Kalman filter, O1)
      state_source: model          # model (open-loop Bouc-Wen observer) | actuator (ideal study)
      limiter: true
      current_lowpass_hz: 0.0      # first-order low-pass of the commanded current (0 = off; O2)
      current_rate_a_per_s: 0.0    # rate limit of the commanded current, A/s (0 = off; observer chains use 10, O5)

    anfis:                         # ANFIS inverse model (section 3.2) and its training data (3.2.1)
      model_file: ""               # "" = the model shipped in railmr_damper/data/anfis_inverse.npz
      mfs_per_input: 2             # grid partition, generalised-bell MFs: 2^5 = 32 rules
      epochs: 300                  # hybrid learning: LSE consequents + Adam on the premise
      learning_rate: 0.01
      ridge: 1.0e-8
      seed: 7
      data_duration_s: 20.0        # first half trains, second half checks
      data_rate_hz: 1000.0
      data_band_hz: 3.0
      data_displacement_amplitude_m: 0.040
      data_current_max_a: 1.0
      input_margin: 0.1            # inputs clipped to the training range +- 10 %
      # loop-trained model (errata A6, used by the hinf chain): same network and training, data = the
      # piston velocity and coil current of observer-skyhook runs (exact inverse) on these track seeds
      loop_model_file: ""          # "" = railmr_damper/data/anfis_inverse_loop.npz
      loop_seeds: [101, 102]       # not among the evaluation seeds 1-20
      # envelope-trained model (errata A7, used by the speed-scheduled hinf): same network and training, data =
      # the hinf-ideal-inverse loop on loop_seeds at every controller.schedule_speeds_kmh, force from the
      # controller's damper model (controller.semi_damper_model)
      envelope_model_file: ""      # "" = railmr_damper/data/anfis_inverse_envelope.npz

    controller:                    # system controllers, section 4.2 (eqs 30-37); docs/controller.md
      default: hinf                # passive | hinf | hinf-ideal-inverse | hinf-printed | active-hinf | skyhook | ... (railmr sim --help)
      alpha: 8.0                   # eq (37), as printed
      beta: 1.0                    # eq (37), as printed
      eq37_gain_compensation: true # K_L x 2/alpha, K_Y x 1/beta: the loop applied is the loop designed
      # Weights alpha*W(s) of eqs (32)-(33), (35)-(36), coefficients exactly as printed.
      #   weight_reading: inverted = use 1/W (peak at the body modes, force penalty rising with
      #   frequency: what the text describes); printed = W as printed (notch / low-pass)
      weight_reading: inverted
      yaw_acc_weight:     {gain: 1.0,    num: [1.0, 1.17, 25.0],      den: [1.0, 15.54, 25.0]}
      yaw_force_weight:   {gain: 1.0e-5, num: [1.0, 132.0, 507400.0], den: [20.0, 3532.0, 507400.0]}  # printed alpha 1e-6
      lateral_acc_weight: {gain: 1.0,    num: [1.0, 2.77, 23.0],      den: [1.0, 15.54, 23.0]}
      lateral_force_weight: {gain: 1.0e-5, num: [1.0, 132.0, 507400.0], den: [20.0, 3532.0, 507400.0]}  # printed alpha 1e-6
      design_c2y: table            # C2y in the design models: table (as printed) | zero (the semi-active plant)
      lateral_a_row3: corrected    # eq (34) A_L row 3: corrected (restoring) | as_printed (unstable)
      lateral_performance: acceleration  # z_L: acceleration (C1L) | velocity (text)
      force_scale_n: 1000.0        # synthesis in kN
      sensor_noise_m_s2: 1.0e-3    # regularising accelerometer noise (SB10AD assumption A4)
      synthesis_timeout_s: 30.0    # SB10AD runs in a child process, killed after this
      gamma_min: 1.0e-3            # gamma bisection bounds
      gamma_max: 1.0e+4
      gamma_tol: 1.0e-3
      gamma_factor: 1.1            # central controller at 1.1 x gamma_opt (avoids the singular optimum)
      verify_tol: 0.02             # verified closed-loop norm <= gamma (1 + verify_tol)
      discretisation: tustin       # tustin | zoh, at simulation.control_period_s
      # hinf-delay (delay-aware design): Pade model of the loop delay + force weight used as given
      design_delay_s: 0.051        # 50 ms sensing + actuation, + 1 ms sample/hold
      pade_order: 3
      delay_design_c2y: zero       # hinf-delay designs on the semi-active plant (no passive C2y)
      delay_force_weight: {gain: 3.0e-6, num: [2.533e-2, 0.2228, 1.0], den: [2.814e-5, 7.427e-3, 1.0]}  # 1 Hz -> 30 Hz high-pass, x900
      skyhook_c_n_s_per_m: 60000.0 # skyhook gain per damper
      skyhook_leak_hz: 0.1         # drift-free integrator corner
      # current shaping (predictive-skyhook, hinf-shaped; semi_active.py, docs/controller.md S1-S4)
      shaping_c_sky_n_s_per_m: 150000.0   # skyhook demand gain per damper
      shaping_predict_s: 0.08      # v + tau a: 50 ms loop delay + the lag of the current low-pass
      shaping_current_lowpass_hz: 3.0     # anti-chatter low-pass of the commanded current
      shaping_current_rate_a_per_s: 0.0   # optional current rate limit (0 = off)
      shaping_clip: true           # zero demand where the predicted piston velocity disagrees
      shaping_hinf_gain: 0.5       # hinf-shaped: scale of the H-infinity force demand
      # observer chains (observer-skyhook, hinf-observer; errata O1-O2, docs/controller.md)
      observer_sky_c_n_s_per_m: 150000.0      # observer-skyhook demand gain per damper
      observer_sky_predict_s: 0.03            # extra prediction for the current low-pass lag
      observer_sky_current_lowpass_hz: 3.0    # anti-chatter low-pass of the shaped current
      observer_sky_current_rate_a_per_s: 15.0 # damper-side coil-current rate limit, observer-skyhook
      hinf_observer_current_rate_a_per_s: 10.0  # damper-side coil-current rate limit, hinf-observer
      # hinf (semi-active H-infinity re-synthesis, errata H13-H16): `railmr control synth --variant semi-active`.
      #   Design on the semi-active plant (C2y = 0); measurement and performance = car-body lateral velocity
      #   at the damper points (the observer predicts it from the four accelerometers); weights used as given:
      #   (tuned on track seeds 21-24, not the evaluation seeds 1-20; docs/controller.md)
      semi_yaw_velocity_weight:     {gain: 45.0,   num: [1.0],         den: [0.008, 1.0]}     # 20 Hz roll-off
      semi_lateral_velocity_weight: {gain: 40.0,   num: [1.0],         den: [0.008, 1.0]}
      semi_yaw_force_weight:        {gain: 1.0e-4, num: [1.59, 1.0],   den: [0.000796, 1.0]}  # rises 0.1 -> 200 Hz
      semi_lateral_force_weight:    {gain: 1.0e-4, num: [0.0159, 1.0], den: [0.000796, 1.0]}  # rises 10 -> 200 Hz
      semi_yaw_design_c2y: zero    # C2y in the semi-active design models (H14): zero (semi-active plant) | table
      semi_lateral_design_c2y: table
      semi_predict_s: 0.0          # prediction beyond the observer's 50 ms (for a current low-pass lag)
      semi_current_lowpass_hz: 0.0 # low-pass of the shaped current (0 = off: the rate limit is the anti-chatter)
      semi_current_rate_a_per_s: 15.0  # damper-side coil-current rate limit
      semi_yaw_priority: 1.0       # weight of the yaw part where a damper bound is hit (1 = clip each damper; >1 trades lateral for yaw)
      constant_current_a: 0.0      # constant-current chain: coil current held on both dampers, A (constant-0A: always 0 A)
      # hinf across the operating envelope (issue 14, docs/controller.md "Across the envelope"): speed-scheduled
      # (the vehicle speed is an input: /railmr/vehicle/speed), designed from what a user has.
      #   Per grid speed: the velocity-weight gains of the two H-infinity loops (H15), the yaw weight of the
      #   force allocation, the damper-side current rate limit; linear between grid points, clamped outside.
      #   (hinf-unscheduled: the issue-4 hinf, designed at simulation.speed_kmh with the semi_* settings above)
      schedule_speeds_kmh: [200.0, 250.0, 300.0, 350.0]
      schedule_yaw_velocity_gain: [45.0, 45.0, 45.0, 45.0]
      schedule_lateral_velocity_gain: [40.0, 40.0, 40.0, 40.0]
      schedule_yaw_priority: [1.0, 1.0, 1.0, 1.0]
      schedule_current_rate_a_per_s: [10.0, 20.0, 15.0, 15.0]  # tuned with the envelope ANFIS (A7): 200 km/h 10 A/s, the fastest with the rear-bogie roll within 4 % on seeds 21-40 (11: -5.2 %, 15: -12 % on 21-24), 250: 20
      semi_damper_model: identified   # the controller's damper model: identified (railmr damper identify) | table (the plant's Table 2)
      semi_damper_model_file: ""      # "" = railmr_damper/data/damper_identified.yaml (rig data of Table 2, 2 % noise)
      semi_observer_noise_m_s2: 0.08  # the hinf observer's accelerometer white noise (m/s^2 RMS)
      semi_observer_bias_rate_m_s2: 1.0e-3  # its random-walk bias state per accelerometer (m/s^2/sqrt(s))

    reliability:                   # faults (issue 7, docs/reliability.md); railmr_msgs_py/reliability.py
      sensor_timeout_s: 0.1        # damper controller: inputs older than this -> fail-safe current + ERROR
      command_timeout_s: 0.1       # MR damper: current command older than this -> fail-safe current
      failsafe_current_a: 0.5      # constant "passive-on" coil current, within [current_min_a, current_max_a]
      max_abs_accel_m_s2: 1000.0   # inputs beyond these (finite but absurd) are rejected and counted
      max_abs_force_n: 1.0e+6
      max_abs_piston_m: 1.0
      max_abs_piston_velocity_m_s: 20.0
      max_abs_current_a: 100.0
      max_stamp_lead_s: 0.1        # a stamp further ahead of the node's clock is rejected
      max_speed_m_s: 150.0         # /railmr/vehicle/speed outside [0, this] (or non-finite) is implausible (issue 14)
      max_speed_rate_m_s2: 5.0     # a speed farther than this x dt (+0.5 m/s) from the last plausible one: implausible
      speed_hold_s: 2.0            # implausible speed: the last plausible one this long, then fail-safe (issue 16)
      speed_gap_samples: 5         # real time: a sample's speed message this many periods behind it is missing (as NaN)
      coil_tolerance_a: 0.1        # damper faults: reported coil current this far from what the command gives ...
      coil_window_samples: 20      # ... in coil_bad_samples of the last this many samples: faulty (WARN, issue 16)
      coil_bad_samples: 10
      coil_recover_s: 0.5          # healthy again after this long within the tolerance
      coil_feedback: true          # the monitored system controller's observers use the reported coil current ...
      coil_feedback_tolerance_a: 0.005  # ... where it differs from their model's by more than this (issue 16)
      restart_nodes: ""            # roles `railmr launch` restarts when they die, e.g. "system_controller,damper_controller"
      max_restarts: 3              # per role
      restart_delay_s: 0.2
      overrun_slack_s: 60.0        # `railmr launch` ends a real-time run not finished 2 x (duration + warm-up) + this after connecting (stacks printed)
      # the system controller's accelerometer monitor (issue 16, observer chains; docs/reliability.md)
      monitor: true                # plausibility checks, exclusion of a faulty accelerometer, fail-safe request
      monitor_arm_s: 1.0           # checks start this long after the first sample (observer converged)
      monitor_z: 8.0               # innovation beyond this many (online) sd ...
      monitor_hits: 3              # ... in this many of the last 5 samples: implausible
      monitor_z_jump: 12.0         # ... or beyond this in a single sample (a step the filter would absorb)
      monitor_z_jump_samples: 1    # ... in this many consecutive samples
      monitor_realtime_z_jump_samples: 2  # real time: two (one-sample spikes of late commands, docs/reliability.md)
      monitor_isolated_others_z: 3.0  # one sensor beyond monitor_z while the other three stay below this (0: off) ...
      monitor_isolated_confirm_z: 1.5  # ... and its next innovation of the same sign beyond this: faulty (0: at once)
      monitor_flat_samples: 5      # this many identical consecutive values: stuck or clipped (raise for a quantised DAQ)
      monitor_gap_samples: 10      # missing this many samples in a row: a gap (faulty); lock-step: also when the others run ahead
      monitor_realtime_gap_samples: 40  # real time: a sensor's sample is given up when the others are this far ahead
      monitor_recover_s: 0.5       # a faulty sensor comes back after this long clean
      monitor_probation_s: 0.2     # faulty again this soon after coming back: held out twice as long (up to 8x)
      monitor_sigma_tau_s: 1.0     # time constant of the online innovation sd
      monitor_sigma_floor_m_s2: 1.0e-4
      monitor_failsafe_count: 2    # this many faulty accelerometers: fail-safe current
      monitor_reset_s: 1.0         # the fail-safe lasting this long (or an absurd prediction): the observer starts over
      monitor_mean_z: 4.0          # mean normalised innovation (EWMA) beyond this: implausible (a small bias)
      monitor_mean_tau_s: 0.02     # ... over this time constant
