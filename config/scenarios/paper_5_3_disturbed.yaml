# Paper Section 5.3: the trajectories of 5.2 with square-pulse disturbances on trolley, bridge
# and drum (paper Fig. 12). Amplitudes about 10% of the actuator limits (10 kN, 15 kN,
# 30 kN m), placed in the settled phases and during the moves.
name: paper_5_3_disturbed
description: >-
  Paper Section 5.3: the 5.2 trapezoidal trajectories with square-pulse external disturbances
  on the trolley, the bridge and the hoisting drum.
mode: lockstep                # realtime | lockstep
duration: 80.0                # [s] of graph time
seed: 3
controller:
  type: afbhsmc               # bhsmc | afbhsmc | lqr
  gain_set: tuned             # tuned | paper
  trajectory: flat            # flat | scurve | trapezoid | step (the paper: trapezoid)
initial_state: [0.0, 0.0, 0.0, 0.0, 0.0, 0.01]   # x [m], y [m], psi [rad], thx, thy [rad], delta [m]
setpoints:                    # t [s]; trolley_x, bridge_y [m]; drum_psi [rad]
  - {t: 0.0, trolley_x: 10.0, bridge_y: 5.0, drum_psi: 15.0}
  - {t: 20.0, trolley_x: 20.0, bridge_y: 10.0}
  - {t: 40.0, bridge_y: 15.0, drum_psi: 10.0}
  - {t: 60.0, trolley_x: 10.0, drum_psi: 15.0}
disturbance:
  pulses:                     # start, width [s]; amplitude [N] (trolley, bridge), [N m] (drum)
    - {joint: trolley_x, start: 12.0, width: 2.0, amplitude: 1000.0}
    - {joint: trolley_x, start: 50.0, width: 1.5, amplitude: -800.0}
    - {joint: bridge_y, start: 15.0, width: 2.0, amplitude: 1500.0}
    - {joint: bridge_y, start: 70.0, width: 2.0, amplitude: -1200.0}
    - {joint: drum_psi, start: 30.0, width: 1.0, amplitude: 2000.0}
    - {joint: drum_psi, start: 66.0, width: 1.5, amplitude: -1500.0}
