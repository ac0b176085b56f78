# The standard battery of `crane-sil evaluate` (docs/scorecard.md).
#
# `crane-sil evaluate --controller X` runs every case below with X and with the baselines
# (--against, default bhsmc,lqr): the same document, seed and pulses for every controller
# (common random numbers), only controller.type (and X's controller.params) differ.
# Off-nominal plants change parameters.crane_plant.* only: the controller keeps the nominal
# model (m_c = 5000 kg, rho = 3e5 N/m). Cable length l = delta + m_c g / rho + r psi
# (r = 0.31 m): psi 5 rad ~ 1.7 m, 15 ~ 4.8 m, 30 ~ 9.5 m, 40 ~ 12.6 m.
name: standard
description: >-
  The paper's 5.1-5.3 cases, diagonal and single-axis moves of several lengths and cable
  lengths, a new target in the middle of a move, hoisting while travelling, payload mass and
  cable stiffness +-30 % (controller nominal), pulse disturbances and a start with the cable
  just above its minimum.
criteria:                     # every case, unless it overrides a key (null drops one)
  no_fault: true              # the case ends without a fault
  swing_max_deg: 6.0          # spatial swing arccos(cos thx cos thy) [deg]; the yardstick's bound
  swing_residual_deg: 0.5     # spatial swing from 1 s after the slowest axis settled [deg]
  overshoot_pct: 2.0          # beyond the unavoidable stopping distance [% of the move]
  final_error_mm: 10.0        # mean over the last second; the drum as cable length r psi [mm]
  yardstick_ratio: 1.3        # settling (2 %) / time-optimal yardstick, worst move
cases:
  # --- the paper -------------------------------------------------------------------------
  - name: paper_5_1
    description: Section 5.1, a 10 m x 10 m move lowering 4.7 m of cable
    base: paper_5_1_step
    criteria: {overshoot_pct: 1.0, swing_residual_deg: 0.1, yardstick_ratio: 1.10}
  - name: paper_5_2
    description: Section 5.2, four target changes 20 s apart
    base: paper_5_2_trapezoid
  - name: paper_5_3
    description: Section 5.2's moves with the paper's square-pulse disturbances
    base: paper_5_3_disturbed
  # --- moves of several lengths and cable lengths ------------------------------------------
  - name: diagonal_short
    description: 3 m x 2 m on a 1.7 m cable
    base: paper_5_1_step
    duration: 12.0
    set:
      initial_state: [0.0, 0.0, 5.0, 0.0, 0.0, 0.0]
      setpoints: [{t: 0.0, trolley_x: 3.0, bridge_y: 2.0, drum_psi: 5.0}]
  - name: diagonal_long
    description: 20 m x 15 m on a 9.5 m cable
    base: paper_5_1_step
    duration: 25.0
    set:
      initial_state: [0.0, 0.0, 30.0, 0.0, 0.0, 0.0]
      setpoints: [{t: 0.0, trolley_x: 20.0, bridge_y: 15.0, drum_psi: 30.0}]
  - name: trolley_only
    description: the trolley alone, 8 m on a 4.8 m cable
    base: paper_5_1_step
    duration: 15.0
    set:
      initial_state: [0.0, 0.0, 15.0, 0.0, 0.0, 0.0]
      setpoints: [{t: 0.0, trolley_x: 8.0}]
  - name: bridge_only_long
    description: the bridge alone, 25 m on a 12.6 m cable
    base: paper_5_1_step
    duration: 25.0
    set:
      initial_state: [0.0, 0.0, 40.0, 0.0, 0.0, 0.0]
      setpoints: [{t: 0.0, bridge_y: 25.0}]
  - name: hoist_lower
    description: the drum alone, lowering 7.8 m (psi 5 -> 30)
    base: paper_5_1_step
    duration: 15.0
    set:
      initial_state: [0.0, 0.0, 5.0, 0.0, 0.0, 0.0]
      setpoints: [{t: 0.0, drum_psi: 30.0}]
  - name: hoist_lift
    description: the drum alone, lifting 7.8 m (psi 30 -> 5)
    base: paper_5_1_step
    duration: 15.0
    set:
      initial_state: [0.0, 0.0, 30.0, 0.0, 0.0, 0.0]
      setpoints: [{t: 0.0, drum_psi: 5.0}]
  # --- operator cases --------------------------------------------------------------------
  - name: new_target_mid_move
    description: 15 m x 10 m, replaced at 3 s (mid-move) by 6 m x 12 m
    base: paper_5_1_step
    duration: 20.0
    set:
      initial_state: [0.0, 0.0, 10.0, 0.0, 0.0, 0.0]
      setpoints:
        - {t: 0.0, trolley_x: 15.0, bridge_y: 10.0, drum_psi: 10.0}
        - {t: 3.0, trolley_x: 6.0, bridge_y: 12.0}
    criteria: {yardstick_ratio: 1.15}
  - name: hoist_while_travelling
    description: 12 m x 8 m while lifting 6.2 m (psi 25 -> 5)
    base: paper_5_1_step
    duration: 20.0
    set:
      initial_state: [0.0, 0.0, 25.0, 0.0, 0.0, 0.0]
      setpoints: [{t: 0.0, trolley_x: 12.0, bridge_y: 8.0, drum_psi: 5.0}]
  # --- off-nominal plants (the controller keeps the nominal model) -----------------------
  - name: payload_minus_30
    description: 5.1 with a 3500 kg payload (nominal 5000 kg)
    base: paper_5_1_step
    set: {parameters.crane_plant.m_c: 3500.0}
    criteria: {yardstick_ratio: 1.10}
  - name: payload_plus_30
    description: 5.1 with a 6500 kg payload
    base: paper_5_1_step
    set: {parameters.crane_plant.m_c: 6500.0}
    criteria: {yardstick_ratio: 1.10}
  - name: stiffness_minus_30
    description: 5.1 with a cable stiffness of 2.1e5 N/m (nominal 3e5)
    base: paper_5_1_step
    set: {parameters.crane_plant.rho: 210000.0}
  - name: stiffness_plus_30
    description: 5.1 with a cable stiffness of 3.9e5 N/m
    base: paper_5_1_step
    set: {parameters.crane_plant.rho: 390000.0}
  # --- disturbances and starts -----------------------------------------------------------
  - name: pulses
    description: 5.1 with pulses during and after the move, and one random pulse per axis
    base: paper_5_1_step
    set:
      seed: 7
      disturbance:
        pulses:
          - {joint: trolley_x, start: 3.0, width: 1.0, amplitude: 1000.0}
          - {joint: bridge_y, start: 12.0, width: 1.0, amplitude: -1500.0}
          - {joint: drum_psi, start: 13.0, width: 1.0, amplitude: 3000.0}
        random: {count: [1, 1, 1], amplitude_min: [500.0, 750.0, 1500.0],
                 amplitude_max: [1000.0, 1500.0, 3000.0], width_min: [0.5, 0.5, 0.5],
                 width_max: [1.0, 1.0, 1.0], window_start: 15.0, window_end: 18.0}
    criteria: {swing_residual_deg: null}   # a pulse after settling swings the load anew
  - name: short_cable_start
    description: >-
      payload -30 %, stiffness +30 % (plant), started with the cable 0.4 mm above its 0.1 m
      minimum, then 8 m x 6 m lowering 3 m
    base: paper_5_1_step
    duration: 15.0
    set:
      parameters.crane_plant.m_c: 3500.0
      parameters.crane_plant.rho: 390000.0
      initial_state: [0.0, 0.0, 0.03988, 0.0, 0.0, 0.0]
      setpoints: [{t: 0.0, trolley_x: 8.0, bridge_y: 6.0, drum_psi: 10.0}]
