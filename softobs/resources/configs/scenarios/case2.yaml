# Paper case 2 (Fig. 4): velocities. The same switching as case 1 with a constant
# angular acceleration of 0.02 rad/s^2 on every coordinate in every subsystem; at each
# switch the plant restarts from q_j at rest, so within a subsystem qdot = a (t - t_j)
# and the true p = M_j qdot grows linearly. Noise-free.
scenario:
  name: case2
  description: "paper case 2: pressure steps with constant acceleration (LPV truth)"
  truth: lpv
  duration: 4.0
  rate: 240.0
  seed: 2
  pressure:
    type: steps
    times: [0.0, 1.0, 2.0, 3.0]
    values: [1.5, 2.5, 3.0, 3.5]
  lpv:
    on_switch: reset
    acceleration: 0.02
    initial_qd: 0.0
