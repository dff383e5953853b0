# issue 16 acceptance: free motion at 3x the marker noise (0.15 mm), slow pressure swing.
scenario:
  name: free_noisy
  description: "free motion, 2 -> 3 -> 2 psi, 0.15 mm marker noise (nonlinear truth)"
  truth: nonlinear
  duration: 6.0
  rate: 240.0
  seed: 15
  pressure:
    type: smooth
    times:  [0.0, 1.0, 3.0, 4.0, 6.0]
    values: [2.0, 2.0, 3.0, 3.0, 2.0]
  noise:
    markers: 1.5e-4
