# Stand-in for the paper's experiment (Fig. 6): 50 s of smooth, manual-like inflation
# to 3.5 psi and deflation, logged at 240 Hz by a tracker with 0.1 mm marker noise,
# 0.01 psi pressure noise and a few marker dropouts. Nonlinear truth, no contact.
scenario:
  name: experiment
  description: "paper Fig. 6 stand-in: manual inflation to 3.5 psi and deflation"
  truth: nonlinear
  duration: 50.0
  rate: 240.0
  seed: 6
  pressure:
    type: smooth
    times:  [0.0, 2.0, 7.0, 10.0, 14.0, 17.0, 22.0, 27.0, 32.0, 36.0, 40.0, 44.0, 48.0, 50.0]
    values: [0.0, 0.0, 1.1, 1.6,  2.4,  2.8,  3.5,  3.5,  3.0,  2.2,  1.5,  0.6,  0.0,  0.0]
  noise:
    markers: 1.0e-4
    pressure: 0.01
  dropouts:
    rate: 0.02
    mean_length: 0.25
