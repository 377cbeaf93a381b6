# Node parameters for the real rig (tdct.launch.py default params_file).
# ROS 2 params-file format; each engineer appends only the sections of their own nodes.
# Units and wiring: docs/hardware.md.

# Force sensors: four Vernier GDX-FOR on USB (HID), one in series with each tendon.
# serials: the USB serial of each tendon's sensor, in tendon order (printed on the sensor;
# or `python -c "import hid; print([d['serial_number'] for d in hid.enumerate(0x08f7, 0x0010)])"`).
/tdct/force_sensor:
  ros__parameters:
    backend: hid               # or godirect (Vernier's GPL package, installed by the user)
    simulate: false
    tendon_count: 4
    serials: ["SET-ME-1", "SET-ME-2", "SET-ME-3", "SET-ME-4"]
    period: 0.01               # s, 100 Hz
    sign: 1.0                  # -1 if pulling the hook reads negative (docs/hardware.md)
    stale_timeout: 0.5         # s, watchdog
    garbled_streak: 5
    tare_samples: 20
    reconnect_backoff: [0.1, 2.0]
    diagnostics_period: 1.0

# FBGS shape sensor: FBGS Shape Sensing software on the interrogator PC (Ethernet, fixed IP).
# Calibrate rotation_rpy, translation and arc_offset once per mounting (docs/hardware.md).
/tdct/fbgs:
  ros__parameters:
    backend: fbgs_tcp
    simulate: false
    host: 192.168.1.10         # the interrogator PC; set to the rig's address
    port: 5001
    rotation_rpy: [0.0, 0.0, 0.0]   # rad, fiber -> tdct_base (R = Rz Ry Rx)
    translation: [0.0, 0.0, 0.0]    # m, fiber origin in tdct_base
    arc_offset: 0.0            # m of fiber before the robot base; measure it
    grid_step: 0.002           # m
    tangent_window: 0.006      # m
    robot_params_file: ""
    frame_id: tdct_base
    stale_timeout: 1.0         # s
    reconnect_backoff: [0.1, 2.0]
    diagnostics_period: 1.0
