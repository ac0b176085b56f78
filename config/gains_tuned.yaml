# BHSMC gain set "tuned" (default): designed by scripts/design_gains.py, see docs/controller.md.
# Every gain matrix of the paper's Section 5 is a parameter (diagonals as lists).
# The nominal lambda1 is shared with crane_fuzzy_tuner through the `/**:` section.
/**:
  ros__parameters:
    lambda1: [182.4634, 182.4634, 10.0]      # [1/s] nominal lambda1 = diag(a, b, c)

crane_controller:
  ros__parameters:
    gain_set: tuned                           # the set these values come from
    upsilon1: [1.0, 1.0, 1.0, 1.0, 1.0, 1.0]  # Upsilon1 diagonal (x y psi thx thy delta) [-]
    Gamma1: [0.8952, 0.8952, 5.5893, 28.7538, 28.7538, 193.1622]  # Gamma1 diagonal: integral gain of Z1 [1/s^2]
    Gamma2: [2.7732, 2.7732, 5.5845, 5.6537, 5.6537, 49.4307]  # Gamma2 diagonal: proportional gain of Z1 [1/s]
    upsilon: [1.0, 1.0, 1.0]                  # Upsilon diagonal [-]
    upsilon2: [1.0, 1.0, 1.0]                 # Upsilon2 diagonal [-]
    upsilon3: [1.0, 1.0, 1.0]                 # Upsilon3 diagonal [-]
    xi: [9260.54, 9260.54, 100.0]                # Xi diagonal [1/s^2]
    xi2: [9260.54, 9260.54, 100.0]               # Xi2 diagonal [1/s^2]
    xi3: [9260.54, 9260.54, 100.0]               # Xi3 diagonal [1/s^2]
    gamma: 0.0                                # gamma in [0, 1] [-]
    gamma1: 0.0                               # gamma1 in [0, 1] [-]
    gamma2: 0.0                               # gamma2 in [0, 1] [-]
    p: 1.0                                    # exponent p > 0 [-]
    alpha1: [1.0, 1.0, 1.0]                   # alpha1 diagonal: weight of s1 in S [-]
    alpha2: [-0.4792, -0.4792, -1.0]          # alpha2 diagonal: weight of s2 in S [-]
    lambda2: [1.0, 1.0, 1.0]                  # lambda2 diagonal: switching gain [units of S/s]
    phi: [0.1, 0.1, 0.1]                      # boundary-layer width of sat(S / phi) [units of S]
