scenario:
  name: sine_free
  description: "held out: free, sine pressure 2 +- 1 psi, 0.3 Hz"
  truth: nonlinear
  duration: 10
  rate: 240.0
  seed: 21
  pressure: {type: sine, mean: 2.0, amplitude: 1.0, frequency: 0.3, phase: 0.0}
  noise: {markers: 5.0e-5}
  solver: {method: Radau, rtol: 1.0e-5, atol: 1.0e-7}
