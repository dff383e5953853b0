scenario:
  name: load_disc2
  description: "known load on disc 2, holds at 0.5, 2 and 3.5 psi"
  truth: nonlinear
  duration: 12
  rate: 240.0
  seed: 15
  pressure:
    type: smooth
    times: [0, 3.7, 4, 7.7, 8]
    values: [0.5, 0.5, 2, 2, 3.5]
  contacts:
    - {disc: 2, rim_deg: 180, force: [0, 0.3, 0], start: 0.5, end: 20.0, ramp: 0.2}
  noise: {markers: 5.0e-5}
  solver: {method: Radau, rtol: 1.0e-5, atol: 1.0e-7}
