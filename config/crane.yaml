# Crane model and plant parameters (ROS 2 parameter file).
# The `/**` section is shared by every node that needs the model (plant, controller, tuner);
# defaults are the paper's Section 5 values. SI units throughout.
/**:
  ros__parameters:
    m_b: 2316.0            # [kg] bridge mass
    m_c: 5000.0            # [kg] payload (cargo) mass
    m_t: 372.0             # [kg] trolley mass
    J: 180.0               # [kg m^2] hoisting drum inertia
    r: 0.31                # [m] hoisting drum radius
    rho: 300000.0          # [N/m] axial cable stiffness
    eta_b: 350.0           # [N s/m] bridge damping
    eta_t: 310.0           # [N s/m] trolley damping
    eta_r: 260.0           # [N s/m] axial cable damping
    eta_m: 170.0           # [N m s/rad] drum damping
    g: 9.81                # [m/s^2] gravitational acceleration
    static_stretch: auto   # [m] static cable stretch; auto = m_c g / rho (delta = 0 at rest)
    min_cable_length: 0.1  # [m] shorter cable -> model fault cable_too_short
    max_cable_length: 30.0 # [m] longer cable -> model fault cable_too_long

crane_plant:
  ros__parameters:
    mode: realtime                                  # realtime | lockstep (docs/contract.md section 7)
    substeps: 1                                     # RK4 sub-steps per 1 ms step
    initial_state: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]  # chi0: x [m], y [m], psi [rad], thx [rad], thy [rad], delta [m]
    initial_velocity: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]  # d(chi0)/dt [m/s, rad/s]
    effort_limit: [10000.0, 15000.0, 30000.0]       # actuator saturation: trolley [N], bridge [N], drum [N m]
    command_timeout: 0.02                           # [s graph time] no command -> safe hold + fault
    command_loss_timeout: 1.0                       # [s graph time] safe hold this long -> command_lost (ends a run)
    lockstep_wall_timeout: 1.0                      # [s wall] lock-step wait for a command before safe hold
    min_subscribers: 0                              # start once /crane/joint_states has this many subscribers
    recorder_window: 0.25                           # [s graph time] lock-step: run at most this far ahead of the recorder's progress; 0 = off
    recorder_wait_timeout: 10.0                     # [s wall] lock-step: stop waiting for a recorder whose progress stalls this long
    lockstep_end: 0.0                               # [s graph time] lock-step: no step after the state at this time (set by the launcher); 0 = never
    payload_decimation: 1                           # [states] /crane/payload on every Nth state only; 1 = every state (integer >= 1)
