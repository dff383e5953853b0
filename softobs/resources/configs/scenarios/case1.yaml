# Paper case 1 (section IV, Fig. 3): angles in the switched LPV system.
# Pressure steps 1.5 -> 2.5 -> 3.0 -> 3.5 psi, one second each; no acceleration, no
# contact. The LPV plant has no restoring force, so at each switch it is re-seated on
# the new operating point: the true q sits at q_j in subsystem j. Noise-free, as the
# paper's simulation.
scenario:
  name: case1
  description: "paper case 1: pressure steps, no acceleration, no contact (LPV truth)"
  truth: lpv
  duration: 4.0
  rate: 240.0
  seed: 1
  pressure:
    type: steps
    times: [0.0, 1.0, 2.0, 3.0]
    values: [1.5, 2.5, 3.0, 3.5]
  lpv:
    on_switch: reset
    acceleration: 0.0
