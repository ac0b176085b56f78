# crane_fuzzy_tuner: fuzzy scheduling of lambda1 (paper Section 4, Table 1; docs/fuzzy.md).
# The nominal lambda1 [a, b, c] is NOT set here: config/gains_*.yaml set it under `/**:` so
# that the controller and the tuner share one value (default: the tuned set's 10, 10, 10).
crane_fuzzy_tuner:
  ros__parameters:
    # scaled input = error / scale; scaled 1.0 is the centre of PB
    error_scale: [1.0, 1.0, 3.0]      # position error x, y, psi [m, m, rad]
    rate_scale: [0.5, 0.5, 1.5]       # velocity error x', y', psi' [m/s, m/s, rad/s]
    input_centres: [-1.0, -0.5, 0.0, 0.5, 1.0]  # NB NS Z PS PB [scaled, dimensionless]
    input_sigma: 0.2123               # Gaussian width [scaled]; neighbours cross at 0.5
    output_centres: [1.0, 1.5, 2.0]   # Z S B [multiples of the nominal lambda1]
    normalize_zero: true              # zero error gives exactly the nominal lambda1
    max_pending: 64                   # states/references kept while waiting for their partner [-]
    warn_period: 2.0                  # minimum interval between repeated warnings [s]
    # lambda1_decimation (default 1: answer every state, 1 kHz; 10: 100 Hz) is shared with the
    # controller: set it under `/**:` (a scenario's parameters./**), not here [-]
