# Paper case 3 (Fig. 5): generalized contact torques in subsystem 3 (3 psi) for 6 s,
# applied from t = 2 s to t = 4 s.
#
# Scaling (a deliberate departure from the paper): the paper drew every torque in
# [-1, 0] N m. In the LPV plant a torque accelerates the robot for as long as it lasts
# (pdot = tau, no restoring force), and this robot's mass matrix is small and badly
# conditioned (eigenvalues 1e-7 ... 5e-3 kg m^2): 1 N m would fling it tens of radians
# from the operating point within the contact. The torques are therefore given as
# tau = M_3 a with a_i drawn uniformly in [-0.015, 0] rad/s^2: over the 2 s of contact
# and the 2 s of drift after it, q stays within about 6 * 0.015 = 0.09 rad of q_3.
scenario:
  name: case3
  description: "paper case 3: step contact torques in subsystem 3 (LPV truth)"
  truth: lpv
  duration: 6.0
  rate: 240.0
  seed: 3
  pressure:
    type: constant
    value: 3.0
  lpv:
    subsystem: 3
    contact:
      start: 2.0
      end: 4.0
      accel_max: 0.015
