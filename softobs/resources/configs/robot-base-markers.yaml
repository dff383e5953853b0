# The reference robot (robot.yaml) with three base markers on the plate that holds its
# root disc: markers on disc 1, the fixed root, whose positions in the root-disc frame are
# known. With them, `softobs estimate --robot configs/robot-base-markers.yaml` reads logs
# in any tracker's frame (the capture volume's) and registers them to the root-disc frame
# by a least-squares rigid transform, per log or per sample on a moving mount
# (docs/formats.md, "The frame of the positions"). Measure the plate markers' positions in
# the root-disc frame (origin at the thread point of disc 1, z along its normal, y
# towards its centre) and put them here; they must not lie on one line.
#
# The reference robot of softobs (MODEL.md section 7): a four-disc, three-thread
# fabric-reinforced inflatable actuator, lying on its side.
#
# Units are SI throughout: metres, kilograms, seconds, radians (angles named *_deg are
# degrees). Frames (MODEL.md 1-2): the frame of disc i has its origin at the point where
# the fabric thread is attached to the rim, z_i along the disc normal (distal), y_i
# towards the disc centre; the world frame is the frame of disc 1 (the fixed root).
# A rim angle theta (degrees, about z_i, from the thread point) is the point
# (r sin theta, r (1 - cos theta), 0): 0 = the thread point, 180 = opposite it.
# Format: FORMATS.md, "Configs (YAML)".

robot:
  name: reference-4disc-base-markers

  # Root first, one entry per disc. radius in m, mass in kg (the root's mass is
  # irrelevant: it is fixed). Optional per disc: inertia: [Ixx, Iyy, Izz] (kg m^2,
  # about the centroid, disc frame); otherwise it follows disc_shape.
  discs:
    - {radius: 0.016, mass: 0.0}
    - {radius: 0.016, mass: 0.022}
    - {radius: 0.016, mass: 0.026}
    - {radius: 0.016, mass: 0.030}
  disc_shape: ring               # ring (thin hoop: m r^2/2, m r^2/2, m r^2) | disc (solid)

  threads:
    length: [0.07, 0.09, 0.07]   # m, one per thread (inextensible)

  gravity: [0.0, -9.81, 0.0]     # m/s^2, in the root-disc frame

  # Rest configuration, rad, (alpha, beta, gamma, psi, phi) per thread: an arc with a
  # slight twist. Flat (5 per thread) or one list of five per thread.
  rest: [0.0, 0.15, 0.04, 0.15, 0.0,
         0.0, 0.19, 0.04, 0.19, 0.0,
         0.0, 0.15, 0.04, 0.15, 0.0]

  # Wall springs, repeated for every neighbouring pair of discs: each joins the rim
  # point at origin_deg on disc i to the rim point at insertion_deg on disc i+1.
  # stiffness in N/m, damping in N s/m (along the spring, default 0). rest_length (m)
  # is omitted: each spring is then stress-free in the rest configuration.
  springs:
    - {origin_deg: 45, insertion_deg: 45, stiffness: 1000.0, damping: 2.0}
    - {origin_deg: 90, insertion_deg: 90, stiffness: 1000.0, damping: 2.0}
    - {origin_deg: 135, insertion_deg: 135, stiffness: 1000.0, damping: 2.0}
    - {origin_deg: 180, insertion_deg: 180, stiffness: 1000.0, damping: 2.0}
    - {origin_deg: 225, insertion_deg: 225, stiffness: 1000.0, damping: 2.0}
    - {origin_deg: 270, insertion_deg: 270, stiffness: 1000.0, damping: 2.0}
    - {origin_deg: 315, insertion_deg: 315, stiffness: 1000.0, damping: 2.0}

  # Joint stiffness about the rest configuration, N m/rad, (alpha, beta, gamma, psi,
  # phi): one number, five numbers (every thread) or one list of five per thread.
  joint_stiffness: [1.5, 1.5, 1.5, 1.5, 1.5]
  joint_damping: 0.0             # N m s/rad, same forms; none on the reference robot
  mass_damping: 30.0             # 1/s, mass-proportional damping -c_M M(q) qdot
  pressure_area: null            # m^2, area the pressure acts on; null = pi r_N^2

  # Markers fixed on the discs (disc: 1 = root). rim_deg: a rim point (degrees, as
  # above), optionally with height (m, along z_i); or position: [x, y, z] in the disc
  # frame (m). The measurement stacks their world positions, in this order.
  markers:
    - {name: m1, disc: 2, rim_deg: 90}
    - {name: m2, disc: 2, rim_deg: 270}
    - {name: m3, disc: 3, rim_deg: 90}
    - {name: m4, disc: 3, rim_deg: 270}
    - {name: m5, disc: 4, rim_deg: 90}
    - {name: m6, disc: 4, rim_deg: 270}
    - {name: m7, disc: 4, rim_deg: 180}
    # base markers: on the root's mounting plate, 1 cm behind disc 1 (m, disc-1 frame)
    - {name: b1, disc: 1, position: [0.021, 0.034, -0.010]}
    - {name: b2, disc: 1, position: [-0.017, 0.027, -0.008]}
    - {name: b3, disc: 1, position: [0.004, -0.012, -0.013]}
