# Node parameters for the simulated rig (every driver with simulate: true).
# ROS 2 params-file format; each engineer appends only the sections of their own nodes.

# Tendon driver (tdct_ros/tendon_driver_node.py): one CiA 402 drive per tendon, tension loop
# closed through force/tendon_<i> (the force sensor node's spring simulation).
/tdct/tendon_driver:
  ros__parameters:
    backend: canopen402
    simulate: true
    tendon_count: 4
    screw_lead: 0.002          # m/rev
    counts_per_rev: 4000
    min_position: 0.0          # m, tendon released
    max_position: 0.02         # m, tendon pulled
    max_velocity: 0.02         # m/s
    acceleration: 0.5          # m/s^2
    node_ids: [1, 2, 3, 4]
    max_tension: 12.0          # N, cut-off (the experiments go to 10 N; setpoints < 12 N)
    rate: 50.0                 # Hz
    min_state_rate: 10.0       # Hz, joint states slower than this: WARN
    force_timeout: 0.5         # s, force watchdog (simulators share the CPU)
    kp: 0.004                  # m/s per N (about 2 kN/m tendons)
    ki: 0.0005
    max_speed: 0.01            # m/s
    integral_band: 0.2         # N
    delay_reference: 0.05      # s, loop delay up to which the gains hold in full (longer: scaled down)

# Insertion driver (tdct_ros/insertion_driver_node.py): the Nitinol backbone axis, 0 <= d <= L.
/tdct/insertion_driver:
  ros__parameters:
    backend: canopen402
    simulate: true
    robot_params_file: ""      # packaged tdct_model parameters (L = 0.16 m)
    screw_lead: 0.002
    counts_per_rev: 4000
    min_position: 0.0
    max_position: 0.16         # m, clamped to L
    max_velocity: 0.02
    acceleration: 0.2
    node_id: 5
    rate: 50.0
    min_state_rate: 10.0       # Hz, joint states slower than this: WARN

# Force sensors (tdct_ros/force_sensor_node.py): one simulated GDX-FOR per tendon behind the
# real HID driver, each encoding the tension the simulated rig measured (sim/tendon_forces).
/tdct/force_sensor:
  ros__parameters:
    backend: hid
    simulate: true
    tendon_count: 4
    serials: ["SIM-1", "SIM-2", "SIM-3", "SIM-4"]
    period: 0.02               # s, 50 Hz: the tension loop's rate (faster samples only cost CPU)
    sign: 1.0
    stale_timeout: 0.5         # s, watchdog
    garbled_streak: 5          # bad packets in a row reported as ERROR
    tare_samples: 20
    reconnect_backoff: [0.1, 2.0]   # s, first and largest delay
    diagnostics_period: 1.0    # s

# FBGS shape sensor (tdct_ros/fbgs_node.py): the real client, connected to the simulated rig's
# loopback Shape Sensing server (endpoint announced on sim/fbgs_endpoint).
/tdct/fbgs:
  ros__parameters:
    backend: fbgs_tcp
    simulate: true             # host/port are then the simulated rig's (sim/fbgs_endpoint)
    rotation_rpy: [0.0, 0.0, 0.0]   # rad, fiber -> tdct_base
    translation: [0.0, 0.0, 0.0]    # m
    arc_offset: 0.05           # m of fiber lead-in before the robot base
    grid_step: 0.002           # m, resampling along 0..L
    tangent_window: 0.006      # m, half chord for the pose orientations
    path_rate: 10.0            # Hz, shape/measured_path (RViz); shape/measured has every frame
    robot_params_file: ""      # packaged tdct_model parameters
    frame_id: tdct_base
    stale_timeout: 1.0         # s, watchdog
    min_frame_rate: 20.0       # Hz, frames slower than this: WARN
    reconnect_backoff: [0.1, 2.0]
    diagnostics_period: 1.0
    stamp_source: device       # shape stamps: when the simulated interrogator measured the frame
    device_time_format: "%d/%m/%Y %H:%M:%S.%f"   # as the simulator writes it

# Model node (tdct_ros/model_node.py): prediction stream and solve services.
/tdct/model:
  ros__parameters:
    robot_params_file: ""      # packaged tdct_model parameters (config/tdct_paper.yaml)
    frame_id: tdct_base
    viz_rate: 10.0             # Hz, nav_msgs/Path and MarkerArray for RViz (shape and tip follow the input)
    ellipsoid_scale: 0.1       # N, force whose tip displacement the ellipsoid marker shows
    tendon_joints: [tendon_1, tendon_2, tendon_3, tendon_4]
    insertion_joint: insertion
    tension_noise_floor: 0.2   # N, measured tensions down to minus this count as slack
    stream_tolerance: 1.0e-9   # N, tip-balance residual of the stream's solves
    input_queue_depth: 50      # inputs queued per topic while a solve runs
    diagnostics_period: 1.0
    estimate_load: mass        # tip load from shape/measured: mass (payload), force or off
    estimate_noise: 0.0002     # m, shape sensor noise per coordinate
    estimate_moment: true      # tendon-moment nuisance (absorbs a tendon-offset model error)

# The simulated rig (tdct_ros/sim_rig_node.py, hw_drivers/sim/rig.py): the one owner of the
# simulated truth. The robot at perturbed parameters, the tendon springs, the payload (which
# the model is not told), the sensors' noise; it serves the FBGS frames and the tensions the
# force sensors encode. The fbgs_* mounting must be the FBGS driver's (section /tdct/fbgs).
/tdct/sim_rig:
  ros__parameters:
    robot_params_file: ""      # the nominal robot (packaged tdct_model parameters)
    sim_param_overrides: ["body_youngs_modulus*=1.02", "tendon_offset+=-0.0001"]  # the simulated robot differs from the model
    spring_stiffness: 2000.0   # N/m, tension = k * max(0, tendon axis position - slack)
    spring_slack: 0.0          # m
    payload_mass: 0.0          # kg on the tip; experiments set sim/payload
    shape_noise: 0.0002        # m per fiber coordinate
    force_noise: 0.005         # N
    seed: 0
    fbgs_rotation_rpy: [0.0, 0.0, 0.0]
    fbgs_translation: [0.0, 0.0, 0.0]
    fbgs_arc_offset: 0.05      # m
    fbgs_rate: 50.0            # Hz
    couple_timeout: 10.0       # s, no shape frames until tendons/joint_states arrives
    insertion_joint: insertion

# Stiffness scheduler (tdct_ros/stiffness_scheduler_node.py): insertion depth for a stiffness
# or a payload. Mode off until an experiment or a user turns it on (payload: the depth lifting
# the estimated tip load highest, Eq. 44). Planning runs on its own thread.
/tdct/stiffness_scheduler:
  ros__parameters:
    tendon_joints: [tendon_1, tendon_2, tendon_3, tendon_4]
    insertion_joint: insertion
    robot_params_file: ""      # packaged tdct_model parameters
    mode: "off"                # off, profile, compliance, max_lift, payload
    payload_target: lift       # payload mode: lift (Eq. 44) or compliance (target_compliance)
    target_compliance: 0.12    # m/N
    d_min: 0.0                 # m
    d_max: 0.16                # m
    max_speed: 0.02            # m/s, setpoint slew limit (the axis' speed)
    rate: 20.0                 # Hz, setpoint publish rate
    replan_period: 0.2         # s
    estimate_window: 0.5       # s, estimates averaged
    estimate_timeout: 1.0      # s, older: stale, the goal is held
    mass_hysteresis: 0.002     # kg
    tension_hysteresis: 0.2    # N
    depth_hysteresis: 0.001    # m
    diagnostics_period: 1.0    # s

# Tip controller (tdct_ros/tip_controller_node.py): MoveTip action and tip/target stream,
# feed-forward from the inverse model, feedback on shape/measured.
/tdct/tip_controller:
  ros__parameters:
    insertion_joint: insertion
    tendon_joints: [tendon_1, tendon_2, tendon_3, tendon_4]
    robot_params_file: ""      # the controller's model (packaged tdct_model parameters)
    feedback: jacobian         # jacobian | resolve (bench/bench_tip_control.py compares them)
    gain: 1.0                  # fraction of the measured error corrected per step
    rate: 50.0                 # Hz, control and setpoint rate (the FBGS rate)
    frames: 12                 # measured shapes averaged per check
    max_frames: 48             # ... up to this many until precise to half the tolerance
    max_tension: 9.5           # N, below the tendon driver's cut-off
    min_depth: 0.0             # m
    max_depth: 0.16            # m, clamped to L
    tension_rate: 20.0         # N/s, slew limit
    depth_rate: 0.02           # m/s, slew limit (the insertion axis' speed)
    tension_tolerance: 0.05    # N, actuators count as arrived
    depth_tolerance: 0.0002    # m
    settle_delay: 0.04         # s, shapes this soon after arrival are not used
    position_tolerance: 0.0005 # m, default success tolerance
    angle_tolerance: 0.0026    # rad (0.15 deg), default success tolerance
    goal_timeout: 60.0         # s
    stale_timeout: 0.3         # s, shape older than this stops the controller (FBGS at 50 Hz; longest gap in a quiet main job: 38 ms)
    state_timeout: 0.4         # s, joint states older than this are a driver fault (startup under load: gaps to 0.29 s)
    stream_orientation: angle  # tip/target orientation: angle (theta_tip + position) | direction (pointing only)
    stream_insertion_mode: free
    diagnostics_period: 1.0
