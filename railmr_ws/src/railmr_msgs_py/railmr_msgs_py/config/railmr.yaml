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
      # Which reading of Table A1's five constants (erratum E4):
      #   german_low_interference: Omega_c=0.8246, Omega_r=0.0206, Omega_s=0.4380 rad/m,
      #                            A_a=6.125e-7, A_v=10.80e-7 (the standard spectrum)
      #   as_printed:              the values exactly as printed in Table A1
      constants: german_low_interference
      # How the one-sided PSD of eqs (15)-(16) enters the random-phase generator (erratum E5):
      #   one_sided_as_two_sided: the one-sided density used as if two-sided (variance x2; the
      #                           reading that reproduces Table 3)
      #   one_sided:              textbook (two-sided = one-sided / 2)
      psd_convention: one_sided_as_two_sided
      wavenumber_min_rad_m: 0.01   # lowest generated spatial frequency (rad/m)
      wavenumber_max_rad_m: 30.0   # highest generated spatial frequency (rad/m)
      include_cross_level: true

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
      dampers_per_bogie: 1
