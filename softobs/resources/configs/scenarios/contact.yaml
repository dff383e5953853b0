# A sustained contact on the nonlinear robot: at 3 psi, a 1 N force (world +y, lifting
# the robot against gravity) on disc 3 at the rim point opposite the fabric, from
# t = 2 s to t = 4 s with 50 ms smooth ramps. 240 Hz, marker noise 0.05 mm.
# This is where the paper's frozen model is blind: in steady state the elastic reaction
# balances the force and the frozen observer reports tau -> 0 (MODEL.md 6).
scenario:
  name: contact
  description: "1 N on disc 3 for 2 s at 3 psi (nonlinear truth)"
  truth: nonlinear
  duration: 6.0
  rate: 240.0
  seed: 4
  pressure:
    type: constant
    value: 3.0
  contacts:
    - {disc: 3, rim_deg: 180, force: [0.0, 1.0, 0.0], start: 2.0, end: 4.0, ramp: 0.05}
  noise:
    markers: 5.0e-5
