# A crane operator's working cycle with the swing-aware (flat) references:
# travel to the pick point, lower the hook, lift the load, travel, lower it, lift the empty
# hook and return. psi grows when the cable pays out (lowering), docs/contract.md section 1.
name: operator_cycle
description: >-
  Operator cycle: travel to the pick point, lower, lift, travel with the load, lower at the
  drop point, lift the hook and return.
mode: lockstep                # realtime | lockstep
duration: 90.0                # [s] of graph time
seed: 4
controller:
  type: afbhsmc               # bhsmc | afbhsmc | lqr
  gain_set: tuned             # tuned | paper
  trajectory: flat            # flat | scurve | trapezoid | step (flat: swing-aware)
initial_state: [0.0, 0.0, 5.0, 0.0, 0.0, 0.0]    # x [m], y [m], psi [rad], thx, thy [rad], delta [m]
setpoints:                    # t [s]; trolley_x, bridge_y [m]; drum_psi [rad]
  - {t: 0.0, trolley_x: 4.0, bridge_y: 3.0}       # travel to the pick point
  - {t: 12.0, drum_psi: 25.0}                     # lower the hook (6.2 m more cable)
  - {t: 24.0, drum_psi: 8.0}                      # lift the load
  - {t: 34.0, trolley_x: 16.0, bridge_y: 12.0}    # travel to the drop point
  - {t: 52.0, drum_psi: 25.0}                     # lower the load
  - {t: 64.0, drum_psi: 5.0}                      # lift the empty hook
  - {t: 74.0, trolley_x: 4.0, bridge_y: 3.0}      # return
