# Another robot, described by its mechanics (docs/model.md, "Another robot"): the spacer-disk
# TDCR of Rao et al.'s tdcr-modeling example (c++/main.cpp, commit 379d34a): a 0.7 mm radius
# NiTi wire (E 54 GPa, G = E / 2.6), 0.4 m long, three tendons 10 mm out on the disks
# (the tendons to the tip), no sliding backbone, no gravity. SI units.
#   .venv/bin/tdct-model solve --params config/spacer_disk_tdcr.yaml --tensions 2,0,1 --depth 0 --tip-force 0.1,0,0
robot:
  length: 0.4
  body_diameter: 0.0014                      # m, the wire: only drawn, the section is given below
  channel_diameter: 0.0
  body_bending_stiffness: 0.010183001347713275   # N m^2, E pi r^4 / 4
  body_torsional_stiffness: 0.007833077959779442 # N m^2, 2 G I
  body_axial_stiffness: 83126.54161398593        # N, E pi r^2
  body_shear_stiffness: 31971.746774609972       # N, G pi r^2
  tendon_offset: 0.010                       # m, pitch radius of the disks
  tendon_angles_deg: [90, -30, 210]          # Rao's tendons 4-6
  body_linear_density: 0.0                   # kg/m: Rao's model has no weight
  backbone_linear_density: 0.0
  gravity: [0.0, 0.0, 0.0]
  steps: 200
  max_tension: 10.0
  max_depth: 0.0                             # no sliding backbone
