# Paper Section 5.1: preset value (set-point) regulation.
# chi0 = (0, 0, 0, 0, 0, 0.01) -> chi_d = (10 m, 10 m, 15 rad, 0, 0, 0).
# The paper feeds the set-point as a constant (step) reference; on the physically consistent
# plant that swings the load by 21 deg and stretches the cable by 15 cm with the tuned gains
# (docs/controller.md, section 3), so this scenario lets the controller's swing-aware (flat)
# reference generator shape the same set-point change. `crane-sil run paper_5_1_step --trajectory step`
# reproduces the paper's raw step.
name: paper_5_1_step
description: >-
  Paper Section 5.1: from chi0 = (0, 0, 0, 0, 0, 0.01) to trolley 10 m, bridge 10 m,
  drum 15 rad (swing-aware flat reference; the paper uses a constant step reference); no
  disturbance.
mode: lockstep                # realtime | lockstep
duration: 20.0                # [s] of graph time
seed: 1
controller:
  type: afbhsmc               # bhsmc | afbhsmc | lqr
  gain_set: tuned             # tuned | paper
  trajectory: flat            # flat | scurve | trapezoid | step (the paper: step)
initial_state: [0.0, 0.0, 0.0, 0.0, 0.0, 0.01]   # x [m], y [m], psi [rad], thx, thy [rad], delta [m]
setpoints:
  - {t: 0.0, trolley_x: 10.0, bridge_y: 10.0, drum_psi: 15.0}   # [s], [m], [m], [rad]
