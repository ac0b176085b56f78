# Robustness study: the set the controller work designs against.
#
# `crane-sil sweep config/sweeps/robustness.yaml --out runs/robustness`
#
# Base: the paper's 5.1 set-point move, plus one random square pulse per actuated axis after
# the move (t in [10, 16] s), the drum starting at 1 rad drawn from the scenario seed. The PLANT's payload mass and cable
# stiffness vary by -30 %, 0, +30 % (parameters.crane_plant.*: the controller keeps the
# nominal model m_c = 5000 kg, rho = 3e5 N/m); the targets and the disturbance seed are
# random (the same n draws for every grid point: common random numbers, so the controllers
# are compared on identical cases). 3 controllers x 3 x 3 plants x 4 draws = 108 cases.
base: paper_5_1_step          # scenario name (config/scenarios) or a file path
duration: 20.0                # [s] per case
set:                          # fixed changes to the base scenario, dotted paths
  initial_state.2: 1.0        # [rad] drum: start with 0.31 m more cable (at psi = 0 the light,
                              # stiff plant, 3500 kg / 3.9e5 N/m, has a 0.098 m cable < 0.1 m)
  disturbance.random.count: [1, 1, 1]                         # pulses per axis
  disturbance.random.amplitude_min: [500.0, 750.0, 1500.0]    # [N, N, N m]
  disturbance.random.amplitude_max: [1000.0, 1500.0, 3000.0]  # ~10 % of u_max
  disturbance.random.width_min: [0.5, 0.5, 0.5]               # [s]
  disturbance.random.width_max: [1.5, 1.5, 1.5]               # [s]
  disturbance.random.window_start: 10.0                       # [s]
  disturbance.random.window_end: 16.0                         # [s]
vary:                         # grid: the cross product of these lists
  controller.type: [bhsmc, afbhsmc, lqr]
  parameters.crane_plant.m_c: [3500.0, 5000.0, 6500.0]        # [kg] payload -30 %, 0, +30 %
  parameters.crane_plant.rho: [210000.0, 300000.0, 390000.0]  # [N/m] cable stiffness -+30 %
random:                       # Monte Carlo: n draws, crossed with the grid
  n: 4
  seed: 2026                  # generator seed of the draws
  setpoints.0.trolley_x: {uniform: [5.0, 15.0]}   # [m]
  setpoints.0.bridge_y: {uniform: [5.0, 15.0]}    # [m]
  setpoints.0.drum_psi: {uniform: [10.0, 18.0]}   # [rad]
  keys:                       # paths that clash with `n` / `seed` go here
    seed: {integers: [0, 100000]}                 # scenario seed: the disturbance draw
