# A lab robot: reference-4disc perturbed (seed 14) as a real one differs from
# its config. The truth the calibration should find; not read by it.
robot:
  name: reference-4disc-lab14
  discs:
    - {radius: 0.016, mass: 0, inertia: [0, 0, 0]}
    - {radius: 0.016, mass: 0.022, inertia: [2.816e-06, 2.816e-06, 5.632e-06]}
    - {radius: 0.016, mass: 0.026, inertia: [3.328e-06, 3.328e-06, 6.656e-06]}
    - {radius: 0.016, mass: 0.03, inertia: [3.84e-06, 3.84e-06, 7.68e-06]}
  disc_shape: ring
  threads:
    length: [0.07, 0.09, 0.07]
  gravity: [0, -9.81, 0]
  rest: [[-0.01409365508, 0.1689796172, 0.0478792091, 0.1525670632, -0.001853847821],
    [0.002890290146, 0.1885101493, 0.02264336032, 0.1792182396, -0.007442963871],
    [-0.00015221508, 0.1457397818, 0.04886599596, 0.1621318463, 0.01073930806]]
  springs:
    # pair 1: discs 1 and 2
    - - {origin_deg: 45, insertion_deg: 45, stiffness: 1165.491659, damping: 2.259577259}
      - {origin_deg: 90, insertion_deg: 90, stiffness: 930.4733334, damping: 1.960602505}
      - {origin_deg: 135, insertion_deg: 135, stiffness: 1101.369653, damping: 2.086950726}
      - {origin_deg: 180, insertion_deg: 180, stiffness: 1180.059393, damping: 2.295586832}
      - {origin_deg: 225, insertion_deg: 225, stiffness: 1070.65874, damping: 1.476276703}
      - {origin_deg: 270, insertion_deg: 270, stiffness: 1024.181604, damping: 2.176251251}
      - {origin_deg: 315, insertion_deg: 315, stiffness: 1131.156711, damping: 2.283268571}
    # pair 2: discs 2 and 3
    - - {origin_deg: 45, insertion_deg: 45, stiffness: 949.3794226, damping: 2.46993668}
      - {origin_deg: 90, insertion_deg: 90, stiffness: 1003.591265, damping: 2.061681053}
      - {origin_deg: 135, insertion_deg: 135, stiffness: 864.3603139, damping: 1.905757688}
      - {origin_deg: 180, insertion_deg: 180, stiffness: 1075.09709, damping: 2.201948895}
      - {origin_deg: 225, insertion_deg: 225, stiffness: 1235.642132, damping: 1.436984278}
      - {origin_deg: 270, insertion_deg: 270, stiffness: 899.3565424, damping: 1.584555701}
      - {origin_deg: 315, insertion_deg: 315, stiffness: 981.4153946, damping: 2.445588061}
    # pair 3: discs 3 and 4
    - - {origin_deg: 45, insertion_deg: 45, stiffness: 829.119922, damping: 1.813296134}
      - {origin_deg: 90, insertion_deg: 90, stiffness: 764.7334194, damping: 2.305559145}
      - {origin_deg: 135, insertion_deg: 135, stiffness: 1213.197769, damping: 1.597290057}
      - {origin_deg: 180, insertion_deg: 180, stiffness: 1126.392529, damping: 2.388668134}
      - {origin_deg: 225, insertion_deg: 225, stiffness: 1238.715364, damping: 2.278774434}
      - {origin_deg: 270, insertion_deg: 270, stiffness: 1129.859476, damping: 1.629598362}
      - {origin_deg: 315, insertion_deg: 315, stiffness: 1211.404188, damping: 1.620760646}
  joint_stiffness: [[1.102444579, 1.882648059, 1.697190444, 1.236981122, 1.685307203],
    [1.723225944, 1.726658906, 2.095160248, 1.913956435, 1.415982557],
    [0.956481365, 1.174314302, 0.9897679892, 1.841340855, 1.851998391]]
  joint_damping: [0, 0, 0, 0, 0]
  mass_damping: 21.08807357
  pressure_area: null
  markers:
    - {name: m1, disc: 2, position: [0.016, 0.016, 0]}
    - {name: m2, disc: 2, position: [-0.016, 0.016, 0]}
    - {name: m3, disc: 3, position: [0.016, 0.016, 0]}
    - {name: m4, disc: 3, position: [-0.01597807256, 0.0168373753, 0]}
    - {name: m5, disc: 4, position: [0.016, 0.016, 0]}
    - {name: m6, disc: 4, position: [-0.01597807256, 0.0168373753, 0]}
    - {name: m7, disc: 4, position: [0, 0.032, 0]}
