# issue 16 acceptance: two 0.25-s collisions with 10 ms ramps, discs 3 and 4, 3 psi.
scenario:
  name: collisions
  description: "0.25-s collisions on disc 3 (1.5 s) and disc 4 (2.5 s) (nonlinear truth)"
  truth: nonlinear
  duration: 4.0
  rate: 240.0
  seed: 14
  pressure:
    type: constant
    value: 3.0
  contacts:
    - {disc: 3, rim_deg: 120, force: [0.5, 0.8, 0.2], start: 1.5, end: 1.75, ramp: 0.01}
    - {disc: 4, rim_deg: 300, force: [-0.3, 0.6, -0.4], start: 2.5, end: 2.75, ramp: 0.01}
  noise:
    markers: 5.0e-5
