# BHSMC gain set "paper": the values printed in the paper's Section 5. On the consistent model
# they diverge (first command about 720 kN with a step reference): expect a `diverged` fault.
# The nominal lambda1 is shared with crane_fuzzy_tuner through the `/**:` section.
/**:
  ros__parameters:
    lambda1: [0.05, 0.06, 0.01]               # [1/s] nominal lambda1 = diag(a, b, c)
    lambda1_decimation: 1                     # [-] the tuner answers every N-th state (1 = 1 kHz, 10 = 100 Hz); docs/fuzzy.md

crane_controller:
  ros__parameters:
    gain_set: paper                           # the set these values come from
    upsilon1: [1.0, 1.0, 1.0, 1.0, 1.0, 1.0]  # Upsilon1 diagonal (x y psi thx thy delta) [-]
    Gamma1: [250.0, 1.0, 2.0, 5000.0, 0.5, 1.0]  # Gamma1 diagonal: integral gain of Z1 [1/s^2]
    Gamma2: [150.0, 15.0, 70.0, 80.0, 20.0, 10.0]  # Gamma2 diagonal: proportional gain of Z1 [1/s]
    upsilon: [1.0, 1.0, 1.0]                  # Upsilon diagonal [-]
    upsilon2: [1.0, 1.0, 1.0]                 # Upsilon2 diagonal [-]
    upsilon3: [1.0, 1.0, 1.0]                 # Upsilon3 diagonal [-]
    xi: [1.0, 1.0, 1.0]                       # Xi diagonal [1/s^2]
    xi2: [1.0, 1.0, 1.0]                      # Xi2 diagonal [1/s^2]
    xi3: [1.0, 1.0, 1.0]                      # Xi3 diagonal [1/s^2]
    gamma: 0.9                                # gamma in [0, 1] [-]
    gamma1: 0.9                               # gamma1 in [0, 1] [-]
    gamma2: 0.9                               # gamma2 in [0, 1] [-]
    p: 3.0                                    # exponent p > 0 [-]
    alpha1: [1000.0, 1000.0, 10.0]            # alpha1 diagonal: weight of s1 in S [-]
    alpha2: [-50.0, -50.0, 30.0]              # alpha2 diagonal: weight of s2 in S [-]
    lambda2: [0.5, 1.0, 1.0]                  # lambda2 diagonal: switching gain [units of S/s]
    phi: [1.0, 1.0, 1.0]                      # boundary-layer width of sat(S / phi) [units of S]
