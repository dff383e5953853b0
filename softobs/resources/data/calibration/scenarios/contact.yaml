scenario:
  name: contact
  description: "held out: unknown 0.55 N contact on disc 3 at 2.8 psi"
  truth: nonlinear
  duration: 8
  rate: 240.0
  seed: 22
  pressure: {type: constant, value: 2.8}
  contacts:
    - {disc: 3, rim_deg: 180, force: [0.0, 0.55, 0.0], start: 2.5, end: 6.5, ramp: 0.1}
  noise: {markers: 5.0e-5}
  solver: {method: Radau, rtol: 1.0e-5, atol: 1.0e-7}
