# issue 16 acceptance: two overlapping contacts on discs 4 and 2 while the pressure
# ramps 2 -> 3.2 psi, 1 % marker dropouts.
scenario:
  name: overlap
  description: "disc 4 1.5-5 s, disc 2 3-6.5 s, pressure 2 -> 3.2 psi (nonlinear truth)"
  truth: nonlinear
  duration: 7.5
  rate: 240.0
  seed: 13
  pressure:
    type: smooth
    times:  [0.0, 1.0, 6.5, 7.5]
    values: [2.0, 2.0, 3.2, 3.2]
  contacts:
    - {disc: 4, rim_deg: 200, force: [0.2, 0.65, -0.15], start: 1.5, end: 5.0, ramp: 0.05}
    - {disc: 2, rim_deg: 90, force: [-0.4, 0.5, 0.3], start: 3.0, end: 6.5, ramp: 0.05}
  noise:
    markers: 5.0e-5
  dropouts:
    rate: 0.1
    mean_length: 0.1
