# Node parameters for the simulated rig (every driver with simulate: true).
# ROS 2 params-file format; each engineer appends only the sections of their own nodes.

# Force sensors (tdct_ros/force_sensor_node.py): one simulated GDX-FOR per tendon behind the
# real HID driver; tension = sim_spring_stiffness * max(0, tendon position - sim_slack) + noise.
/tdct/force_sensor:
  ros__parameters:
    backend: hid
    simulate: true
    tendon_count: 4
    serials: ["SIM-1", "SIM-2", "SIM-3", "SIM-4"]
    period: 0.01               # s, 100 Hz
    sign: 1.0
    stale_timeout: 0.5         # s, watchdog
    garbled_streak: 5          # bad packets in a row reported as ERROR
    tare_samples: 20
    reconnect_backoff: [0.1, 2.0]   # s, first and largest delay
    diagnostics_period: 1.0    # s
    sim_spring_stiffness: 2000.0    # N/m
    sim_slack: 0.0             # m
    sim_noise: 0.005           # N

# FBGS shape sensor (tdct_ros/fbgs_node.py): loopback Shape Sensing server whose true shape is
# the tdct_model solution with perturbed parameters at the current actuation.
/tdct/fbgs:
  ros__parameters:
    backend: fbgs_tcp
    simulate: true             # host/port are then the simulator's (a free loopback port)
    rotation_rpy: [0.0, 0.0, 0.0]   # rad, fiber -> tdct_base
    translation: [0.0, 0.0, 0.0]    # m
    arc_offset: 0.05           # m of fiber lead-in before the robot base
    grid_step: 0.002           # m, resampling along 0..L
    tangent_window: 0.006      # m, half chord for the pose orientations
    robot_params_file: ""      # packaged tdct_model parameters
    frame_id: tdct_base
    stale_timeout: 1.0         # s, watchdog
    reconnect_backoff: [0.1, 2.0]
    diagnostics_period: 1.0
    sim_param_overrides: ["body_youngs_modulus*=1.05", "tendon_offset+=-0.0003"]
    sim_noise: 0.0002          # m per coordinate
    sim_rate: 50.0             # Hz
    insertion_joint: insertion
