# BHSMC gain set "tuned" (default): designed by scripts/design_gains.py, see docs/controller.md.
# Every gain matrix of the paper's Section 5 is a parameter (diagonals as lists).
# The nominal lambda1 is shared with crane_fuzzy_tuner through the `/**:` section.
/**:
  ros__parameters:
    lambda1: [10.0, 10.0, 10.0]               # [1/s] nominal lambda1 = diag(a, b, c)
    lambda1_decimation: 1                     # [-] the tuner answers every N-th state (1 = 1 kHz, 10 = 100 Hz); docs/fuzzy.md

crane_controller:
  ros__parameters:
    gain_set: tuned                           # the set these values come from
    upsilon1: [1.0, 1.0, 1.0, 1.0, 1.0, 1.0]  # Upsilon1 diagonal (x y psi thx thy delta) [-]
    Gamma1: [1.4956, 1.4956, 5.5893, 17.6309, 17.6309, 193.1622]  # Gamma1 diagonal: integral gain of Z1 [1/s^2]
    Gamma2: [6.1795, 6.1795, 5.5845, 1.9609, 1.9609, 49.4307]  # Gamma2 diagonal: proportional gain of Z1 [1/s]
    upsilon: [1.0, 1.0, 1.0]                  # Upsilon diagonal [-]
    upsilon2: [1.0, 1.0, 1.0]                 # Upsilon2 diagonal [-]
    upsilon3: [1.0, 1.0, 1.0]                 # Upsilon3 diagonal [-]
    xi: [100.0, 100.0, 100.0]                 # Xi diagonal [1/s^2]
    xi2: [100.0, 100.0, 100.0]                # Xi2 diagonal [1/s^2]
    xi3: [100.0, 100.0, 100.0]                # Xi3 diagonal [1/s^2]
    gamma: 0.0                                # gamma in [0, 1] [-]
    gamma1: 0.0                               # gamma1 in [0, 1] [-]
    gamma2: 0.0                               # gamma2 in [0, 1] [-]
    p: 1.0                                    # exponent p > 0 [-]
    alpha1: [1.0, 1.0, 1.0]                   # alpha1 diagonal: weight of s1 in S [-]
    alpha2: [-1.4452, -1.4452, -1.0]          # alpha2 diagonal: weight of s2 in S [-]
    lambda2: [1.0, 1.0, 1.0]                  # lambda2 diagonal: switching gain [units of S/s]
    phi: [0.1, 0.1, 0.1]                      # boundary-layer width of sat(S / phi) [units of S]
