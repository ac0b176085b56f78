# crane_controller: reference generation, limits, timeouts (docs/controller.md).
# Gains: config/gains_tuned.yaml (default) or config/gains_paper.yaml; model: crane.yaml.
crane_controller:
  ros__parameters:
    controller_type: bhsmc                    # bhsmc | afbhsmc | lqr
    gain_set: tuned                           # tuned | paper: defaults of the BHSMC gain parameters
    trajectory: flat                          # flat | scurve | trapezoid | step (flat: swing-aware payload plan, references by differential flatness)
    swing_limit: 0.1                          # flat: planned bound of the spatial swing hypot(thx, thy) [rad]
    effort_share: 0.9                         # flat: share of u_max the reference may use, the rest is left to the feedback [-]
    afbhsmc_variant: slope                    # afbhsmc: what the tuner's lambda1 changes: slope (first-layer slopes of x, y, psi) | paper (eq 46: the surface S = 0 never turns)
    observer_time_constant: 0.02              # bhsmc/afbhsmc: drum input-disturbance observer filter (holding-torque mismatch), 0 = off [s]
    payload_estimation: true                  # estimate the payload mass online (drum torque balance) for the law's model and the flat reference's later plans
    payload_estimator_time_constant: 0.5      # payload estimation: forgetting time constant of the least-squares sums [s]
    payload_mass_range: [0.5, 2.0]            # payload estimation: bounds of the estimate, shares of the nominal m_c [-]
    v_max: [3.0, 3.0, 4.0]                    # reference velocity limit x [m/s], y [m/s], psi [rad/s]
    a_max: [1.0, 1.0, 2.0]                    # reference acceleration limit x [m/s^2], y [m/s^2], psi [rad/s^2]
    j_max: [2.0, 2.0, 4.0]                    # reference jerk limit x [m/s^3], y [m/s^3], psi [rad/s^3]
    ramp_speed: [1.0, 1.0, 2.0]               # trapezoid mode ramp speed x [m/s], y [m/s], psi [rad/s]
    x_range: [-1.0, 30.0]                     # trolley workspace [m]
    y_range: [-1.0, 60.0]                     # bridge workspace [m]
    cable_margin: 0.2                         # psi workspace = rest cable length within [min, max]_cable_length -+ margin [m]
    cable_stiffness_margin: 0.3               # a start below the workspace holds trolley and bridge until the cable has room for the swing on a cable this share stiffer than modelled; 0 = trust the model [-]
    u_max: [10000.0, 15000.0, 30000.0]        # actuator limits trolley [N], bridge [N], drum [N m]
    resync_gap: 0.1                           # [s graph time] state gap -> bumpless restart (reference re-planned, integrals reset)
    hold_gap: 0.02                            # [s graph time] the plant's command_timeout (crane-sil sets it from there, 0 in lock-step; this value is then not used): state gap > it + 1 ms -> the plant held: integrals and observer re-initialised, reference kept (re-planned once the held time adds up to resync_gap)
    state_timeout: 0.5                        # real time: no complete state for this long (wall) -> stale_state fault [s]
    lambda1_timeout: 0.05                     # afbhsmc: no valid lambda1 for this long -> nominal gains [s]
    lambda1_ratio_range: [0.05, 20.0]         # accepted lambda1 / nominal lambda1 range [-]
    divergence_factor: 20.0                   # bhsmc/afbhsmc: demand beyond this factor times u_max -> diverged fault [-]
    max_swing: 1.0                            # swing angle beyond this -> diverged fault [rad]
    max_pending_setpoints: 64                 # future setpoints kept in the queue [-]
    max_replan_rate: 10.0                     # at most this many re-plans for setpoints per second (graph time); setpoints due in between are coalesced, per axis the latest wins [1/s]
    initial_target: ''                        # x [m], y [m], psi [rad] to move to from the start; '' / [] = hold the first state
    reference_decimation: 1                   # [commands] /crane/reference on every Nth command only; 1 = every one (integer >= 1; a composed tuner still gets every reference)
    surfaces_decimation: 1                    # [commands] /crane/controller/surfaces on every Nth command only; 1 = every one (integer >= 1)
    # LQR baseline (controller_type: lqr)
    lqr_q: [100.0, 100.0, 10.0, 400.0, 400.0, 10000.0, 4.0, 4.0, 1.0, 100.0, 100.0, 100.0, 10.0, 10.0, 1.0]  # state weight diagonal: x y psi thx thy delta, their rates, int e_x int e_y int e_psi [1/unit^2]
    lqr_r: [1.0e-08, 1.0e-08, 1.0e-08]        # input weight diagonal [1/N^2, 1/(N m)^2]
    lqr_schedule_points: 12                   # cable lengths of the gain schedule (geometric) [-]
