# Paper Section 5.1: preset value (set-point) regulation.
# chi0 = (0, 0, 0, 0, 0, 0.01) -> chi_d = (10 m, 10 m, 15 rad, 0, 0, 0), constant references.
name: paper_5_1_step
description: >-
  Paper Section 5.1: from chi0 = (0, 0, 0, 0, 0, 0.01) to trolley 10 m, bridge 10 m,
  drum 15 rad with constant (step) references; no disturbance.
mode: lockstep                # realtime | lockstep
duration: 20.0                # [s] of graph time
seed: 1
controller:
  type: afbhsmc               # bhsmc | afbhsmc | lqr
  gain_set: tuned             # tuned | paper
  trajectory: step            # scurve | trapezoid | step
initial_state: [0.0, 0.0, 0.0, 0.0, 0.0, 0.01]   # x [m], y [m], psi [rad], thx, thy [rad], delta [m]
setpoints:
  - {t: 0.0, trolley_x: 10.0, bridge_y: 10.0, drum_psi: 15.0}   # [s], [m], [m], [rad]
