# Observer settings of softobs (MODEL.md sections 5-6; format: FORMATS.md, "Configs
# (YAML)"). Every key has a default except operating_points; unknown keys are errors.
# Units: pressures in pressure_unit, everything else SI (rad, s, N m).
#
# The paper's observer (eq. 7) for its noise-free simulated cases 1-3, whose plant is
# the switched LPV system itself: the frozen model (which IS that plant), the paper's
# linear measurement, a large L for fast convergence after the re-seating jumps at each
# switch, and no torque filter. Mass-scaled and implicit (MODEL.md 6): the literal form
# diverges on this robot (see docs/observer.md).

observer:
  # Operating pressures of the switched LPV system (the paper's four), strictly
  # increasing, in pressure_unit. One subsystem per point; the active one is the
  # nearest to the measured pressure (boundaries at the midpoints).
  operating_points: [1.5, 2.5, 3.0, 3.5]
  pressure_unit: psi             # psi | kPa | Pa   (1 psi = 6894.757293168361 Pa)

  form: scaled                   # scaled (corrections multiplied by M_j) | literal (paper)
  parameterization: acceleration # acceleration (tau^ algebraic) | torque (paper's x2 form)
  model: frozen                  # frozen (paper) | linearized | nonlinear: model for Theta
  measurement: linear            # linear (q_j + C1_j^+ (y - y_j)) | nonlinear (Levenberg-Marquardt)

  discretization:
    method: implicit             # implicit (chattering-free) | explicit (Euler)
    substeps: 1                  # integration substeps per sample interval, >= 1

  # Gains: one mapping shared by all subsystems, or a list with one mapping per
  # operating point. k1, k3, k5 are Levant's lambda_2, lambda_1, lambda_0 (> 0);
  # k2, k4, k6 linear gains (>= 0; they must keep the linear part Hurwitz for L);
  # L > 0, with the scaled form a bound on the third derivative of q, rad/s^3.
  gains:
    k1: 2.0
    k2: 0.0
    k3: 1.5
    k4: 0.0
    k5: 1.1
    k6: 0.0
    L: 2000.0

  switching:
    hysteresis: 0.0              # >= 0, in pressure_unit; 0 = switch at the midpoints

  initial:
    q: operating_point           # operating_point | rest | measurement (the first q_m) | a number (rad) | n numbers
    qd: 0.0                      # rad/s: a number (every coordinate) or n numbers

  torque_filter: 0.0             # s, >= 0: low-pass on tau^; 0 = none
  torque_filter_phase: auto      # auto | zero (forward-backward) | causal; auto: zero if structured

  contact:
    threshold: null              # N m on |tau^|; null = factor x the free-motion noise floor
    factor: 15.0                 # > 0, used when threshold is null (free motion peaks near 12)
    release: 0.5                 # in (0, 1]: a contact ends below release x threshold
    min_duration: 0.05           # s, >= 0: shorter intervals are not reported
    skip: 1.0                    # s, >= 0: no detection while the observer converges
    estimator: structured        # structured (tau_* from the contacts found) | none (as before)

  precompute:
    pressure_step: 0.05          # > 0, in pressure_unit: continuation step from rest
    tolerance: 1.0e-10           # > 0, N m: equilibrium residual tolerance
    max_iterations: 50           # >= 1: Newton iterations per continuation step
