# issue 16 acceptance: a steady 0.7 N contact on disc 4 at 2.5 psi, 1 % marker dropouts.
scenario:
  name: steady
  description: "0.7 N on disc 4 at 2.5 psi, 1.6-3.1 s (nonlinear truth)"
  truth: nonlinear
  duration: 4.5
  rate: 240.0
  seed: 11
  pressure:
    type: constant
    value: 2.5
  contacts:
    - {disc: 4, rim_deg: 200, force: [0.2, 0.65, -0.15], start: 1.6, end: 3.1, ramp: 0.05}
  noise:
    markers: 5.0e-5
  dropouts:
    rate: 0.1
    mean_length: 0.1
