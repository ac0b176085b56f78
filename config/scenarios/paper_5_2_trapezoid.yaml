# Paper Section 5.2: trajectory tracking without external disturbances.
# Trapezoidal references (ramp, hold) for trolley, bridge and drum; the references change at
# 0, 20, 40 and 60 s as in the paper's Figs. 10 and 14 (the paper prints no values: these
# reproduce the figures' shape, moves of 5-10 m and a lift/lower of 5 rad = 1.55 m of cable).
name: paper_5_2_trapezoid
description: >-
  Paper Section 5.2: trapezoidal reference trajectories for trolley, bridge and drum with
  reference changes at 20, 40 and 60 s; no disturbance.
mode: lockstep                # realtime | lockstep
duration: 80.0                # [s] of graph time
seed: 2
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
