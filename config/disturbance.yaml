# Square disturbance pulses (crane_disturbance). Explicit pulses are parallel lists; random
# pulses are drawn per joint (trolley_x, bridge_y, drum_psi) from a seeded generator.
crane_disturbance:
  ros__parameters:
    pulse_joint: []                          # joint of each explicit pulse
    pulse_start: []                          # [s] pulse start (graph time from the first state)
    pulse_width: []                          # [s] pulse width
    pulse_amplitude: []                      # [N] trolley/bridge, [N m] drum
    random_count: [0, 0, 0]                  # random pulses per joint
    random_amplitude_min: [0.0, 0.0, 0.0]    # |amplitude| lower bound per joint [N, N, N m]
    random_amplitude_max: [0.0, 0.0, 0.0]    # |amplitude| upper bound per joint [N, N, N m]
    random_width_min: [0.5, 0.5, 0.5]        # [s] width lower bound per joint
    random_width_max: [1.0, 1.0, 1.0]        # [s] width upper bound per joint
    random_window_start: 0.0                 # [s] random pulses start after
    random_window_end: 60.0                  # [s] random pulses end before
    seed: 0                                  # random generator seed (same seed, same pulses)
    lead_time: 0.5                           # [s] publish each edge this long before its stamp
