# Robot parameters of the TDCT soft robot, Table 2 of Xiao et al. (2022), SI units.
# Frame tdct_base: origin at the base of the soft body, z along the unloaded backbone,
# tendon 1 at +y, tendons counter-clockwise seen from the tip.
robot:
  length: 0.160                    # m, soft robot length L (Table 2)
  body_diameter: 0.020             # m, outer diameter of the soft body (Table 2)
  channel_diameter: 0.0015         # m, Nitinol insertion channel (Table 2)
  body_youngs_modulus: 0.85e6      # Pa, Elastosil M4601, calibrated by the paper (Table 2)
  body_poisson_ratio: 0.5          # (Table 2)
  backbone_outer_diameter: 1.397e-3  # m, Nitinol tube OD (Table 2)
  backbone_inner_diameter: 1.118e-3  # m, Nitinol tube ID (Table 2)
  backbone_youngs_modulus: 83.0e9  # Pa, material certificate (Table 2)
  backbone_poisson_ratio: 0.33     # (Table 2)
  # ASSUMPTION (not in the paper): tendon channel offset from the axis. The 20 mm body
  # with four channels and a 1.5 mm central channel suggests ~7 mm.
  tendon_offset: 0.007             # m
  tendon_angles_deg: [90, 180, 270, 0]   # tendon 1 at +y, counter-clockwise from the tip
  # ASSUMPTION (not in the paper): silicone ~1.1 g/cm^3 times the body section A1.
  body_linear_density: 0.3436      # kg/m
  # ASSUMPTION (not in the paper): Nitinol 6450 kg/m^3 times the tube section.
  backbone_linear_density: 3.55e-3 # kg/m
  gravity: [0.0, -9.81, 0.0]       # m/s^2, the rig is horizontal: gravity along -y
  steps: 50                        # RK4 steps over the whole length (split by segment); 50 gives ~1 nm tip error
  max_tension: 10.0                # N, tau_max: largest tendon tension the rig applies
  transition_model: paper          # paper (Eq. 31) | tendon_kink (keeps the tendon's point force at d); see docs/model.md
