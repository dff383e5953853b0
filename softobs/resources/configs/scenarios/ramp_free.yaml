# Free motion for the false-contact check: a smooth pressure ramp from 1.5 to 3.5 psi
# and back, no contact, on the nonlinear robot; 240 Hz, marker noise 0.05 mm (as
# contact.yaml, so that the two false/true torque levels compare on equal terms).
scenario:
  name: ramp_free
  description: "pressure ramp 1.5 -> 3.5 -> 1.5 psi, no contact (nonlinear truth)"
  truth: nonlinear
  duration: 8.0
  rate: 240.0
  seed: 5
  pressure:
    type: smooth
    times:  [0.0, 1.0, 4.0, 5.0, 7.5, 8.0]
    values: [1.5, 1.5, 3.5, 3.5, 1.5, 1.5]
  noise:
    markers: 5.0e-5
