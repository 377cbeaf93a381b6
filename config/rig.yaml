# Node parameters for the real rig (tdct.launch.py default params_file).
# ROS 2 params-file format; each engineer appends only the sections of their own nodes.
# Units and wiring: docs/hardware.md.

# Tendon driver: CiA 402 drives on SocketCAN can0, tendons 1-4 = node IDs 1-4.
/tdct/tendon_driver:
  ros__parameters:
    backend: canopen402        # or tmcl (then set ports, baudrate, module_addresses)
    simulate: false
    tendon_count: 4
    can_interface: socketcan
    can_channel: can0
    node_ids: [1, 2, 3, 4]
    heartbeat_period: 0.1      # s
    # Unit factors (sources: docs/hardware.md "Unit factors"): counts_per_m =
    # counts_per_rev * gear_ratio / screw_lead. CiA 402 positions are encoder counts (0x6064,
    # 0x607A; the drive's 0x608F/0x6091/0x6092 factor group left at 1:1), velocities counts/s
    # (0x6081), accelerations counts/s^2 (0x6083/0x6084).
    screw_lead: 0.002          # m/rev; lead-screw datasheet (measure: travel of 10 turns / 10)
    counts_per_rev: 4000       # 1000-line quadrature encoder x 4 (drive's 0x608F:1)
    gear_ratio: 1.0            # motor turns per screw turn (direct drive)
    invert: false
    # backend tmcl (TMCM-1140, 1.8 deg motor): counts_per_rev 51200 = 200 full steps x 256
    # microsteps (AP 140 = 8); speeds/accelerations in TMC429 units at f_clk 16 MHz are
    # converted by the driver (units: tmc429).
    min_position: 0.0          # m
    max_position: 0.02         # m, pull travel available
    max_velocity: 0.01         # m/s
    acceleration: 0.1          # m/s^2
    max_tension: 12.0          # N, cut-off above the 10 N working range (setpoints < 12 N)
    rate: 50.0                 # Hz
    min_state_rate: 10.0       # Hz, joint states slower than this: WARN
    force_timeout: 0.3         # s
    kp: 0.004                  # retune for the real tendon stiffness (docs/hardware.md)
    ki: 0.0005
    max_speed: 0.01
    integral_band: 0.2
    delay_reference: 0.05      # s (tension_control.TensionController: longer delays scale the gains down)
    reconnect_delay: 0.2
    reconnect_max_delay: 5.0

# Insertion driver: CiA 402 drive, node ID 5 on can0 (or backend zaber on a serial port).
/tdct/insertion_driver:
  ros__parameters:
    backend: canopen402        # or zaber (then set port, baudrate, device_number, axis_number)
    simulate: false
    robot_params_file: ""
    can_interface: socketcan
    can_channel: can0
    node_id: 5
    heartbeat_period: 0.1
    screw_lead: 0.002          # m/rev (unit factors: docs/hardware.md)
    counts_per_rev: 4000       # encoder counts per motor turn (1000 lines x 4)
    # backend zaber (X-LSM stage): counts are microsteps; screw_lead 0.0006096 and
    # counts_per_rev 12800 (64 microsteps x 200 steps, 0.047625 um per microstep; check the
    # stage's datasheet). maxspeed = microsteps/s x 1.6384, accel = microsteps/s^2 x 0.16384.
    min_position: 0.0
    max_position: 0.16         # m, clamped to L
    max_velocity: 0.005        # m/s
    acceleration: 0.05         # m/s^2
    position_tolerance: 1.0e-5 # m
    rate: 50.0
    min_state_rate: 10.0       # Hz, joint states slower than this: WARN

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
    host: ""                   # SET ME: the interrogator PC's address (unset: "not configured")
    port: 5001
    rotation_rpy: [0.0, 0.0, 0.0]   # rad, fiber -> tdct_base (R = Rz Ry Rx)
    translation: [0.0, 0.0, 0.0]    # m, fiber origin in tdct_base
    arc_offset: 0.0            # m of fiber before the robot base; measure it
    grid_step: 0.002           # m
    tangent_window: 0.006      # m
    robot_params_file: ""
    frame_id: tdct_base
    stale_timeout: 1.0         # s
    min_frame_rate: 20.0       # Hz, frames slower than this: WARN
    reconnect_backoff: [0.1, 2.0]
    diagnostics_period: 1.0
    stamp_source: device       # shape stamps: when the interrogator measured (device) or read (receipt)
    device_time_format: "%d/%m/%Y %H:%M:%S.%f"   # CHECK: the date/time fields of one frame (docs/hardware.md)

# Model node (tdct_ros/model_node.py): prediction stream and solve services.
/tdct/model:
  ros__parameters:
    robot_params_file: ""      # packaged tdct_model parameters (config/tdct_paper.yaml)
    frame_id: tdct_base
    viz_rate: 30.0             # Hz, nav_msgs/Path and MarkerArray (shape and tip follow the input)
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
    depth_rate: 0.005          # m/s, slew limit (the insertion axis' speed)
    tension_tolerance: 0.05    # N, actuators count as arrived
    depth_tolerance: 0.0002    # m
    settle_delay: 0.04         # s, shapes this soon after arrival are not used
    position_tolerance: 0.0005 # m, default success tolerance
    angle_tolerance: 0.0026    # rad (0.15 deg), default success tolerance
    goal_timeout: 60.0         # s
    stale_timeout: 0.3         # s, shape older than this stops the controller (FBGS at 50 Hz)
    state_timeout: 0.3         # s, joint states older than this are a driver fault
    stream_orientation: angle  # tip/target orientation: angle (theta_tip + position) | direction (pointing only)
    stream_insertion_mode: free
    diagnostics_period: 1.0
