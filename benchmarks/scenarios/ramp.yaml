# issue 16 acceptance: free motion, pressure ramp 1.5 -> 3.5 psi, no contact.
scenario:
  name: ramp
  description: "pressure ramp 1.5 -> 3.5 psi, no contact (nonlinear truth)"
  truth: nonlinear
  duration: 5.0
  rate: 240.0
  seed: 12
  pressure:
    type: smooth
    times:  [0.0, 1.0, 4.0, 5.0]
    values: [1.5, 1.5, 3.5, 3.5]
  noise:
    markers: 5.0e-5
