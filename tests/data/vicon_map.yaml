# softobs marker name: the export's marker label
markers:
  m1: "Robot:base"
  m2: "Robot:mid"
  m3: "Robot:tip"
