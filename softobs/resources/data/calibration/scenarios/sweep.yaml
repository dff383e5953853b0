scenario:
  name: sweep
  description: "free pressure sweep 0 -> 3.5 -> 0 psi, 2-s holds"
  truth: nonlinear
  duration: 22
  rate: 240.0
  seed: 14
  pressure:
    type: smooth
    times: [0, 1.7, 2, 3.7, 4, 5.7, 6, 7.7, 8, 9.7, 10, 11.7, 12, 13.7, 14, 15.7, 16, 17.7, 18, 19.7, 20]
    values: [0, 0, 0.7, 0.7, 1.4, 1.4, 2.1, 2.1, 2.8, 2.8, 3.5, 3.5, 2.8, 2.8, 2.1, 2.1, 1.4, 1.4, 0.7, 0.7, 0]
  noise: {markers: 5.0e-5}
  solver: {method: Radau, rtol: 1.0e-5, atol: 1.0e-7}
