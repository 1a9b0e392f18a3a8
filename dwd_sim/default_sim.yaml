# The simulated robot behind "dwd-sim": every imperfection the plant models, with its default.
# `--sim-config FILE` overrides these key by key (a file need only name what it changes).
# Sources: [P] the paper (reference/000_2e9473f3543ecf4a.txt), [M] the RS00 manual
# (reference/robstride-rs00-can.md), [V] Vectran fibre datasheets, [C] chosen here
# where no source gives a number (the reason is beside it).
#
# Switching a realism term off, for a model-error study (each alone, or together):
#   WDU friction          wdu: {friction_n: 0, friction_per_tension: 0}  (motor.coulomb_nm: 0 for the gearbox's too)
#   wire stretch          wire: {axial_stiffness_n: null}      an inextensible rope (slack-capable; a stiff constraint: 1/7-1/30 of the stretch)
#   radius growth         wire: {radius_growth: false}         the winding radius stays at the motor-unit's
#   encoder quantisation  motor: {encoder_counts_per_rev: null} exact angles (the CAN frame's uint16 stays: that is the protocol)
#   feedback latency      motor: {feedback_latency_s: 0}
#   velocity noise        motor: {velocity_noise_rad_s: 0}
#   backlash              engage: {motor_arm: {backlash_rad: 0}, arm_ee: {backlash_rad: 0}}
#   equal-angle model     joints: {enforce_assumed: [continuum_arm]}  the units tied to their masters
physics:
  timestep_s: 0.001           # [C] 1 kHz: the wire at its real stiffness (EA / free length), the features
                              #     and the continuum arm's 40 g units stay stable at any tension up to
                              #     450 N (the features' stiffness is set for it: dwd_sim/assembly.py);
                              #     0.0005 doubles the cost; must be ≤ 1 ms
  update_period_s: 0.002      # [C] whole physics steps: how often the plant refreshes what MuJoCo cannot
                              #     compute itself (wire stiffness from its free length, WDU friction from
                              #     the tension, the torque-speed line, feature engagement); independent of the host
  integrator: discrete        # [C] damping and stiffness of joints, wires and actuators (the motors' Kd too)
                              #     inside the constraint solve, implicitly. Each wire spans the motor-unit's
                              #     and the module's branches of the tree: implicitfast integrates such a
                              #     tendon's damping explicitly from MuJoCo 4.2 on (4.1: partly implicitly),
                              #     and the stiff wire on the continuum arm's light units then rattles
                              #     (tests/test_sim_hold.py); discrete steps it the same on 4.1 and 4.2
  cone: pyramidal             # [C] friction cone; elliptic grips more faithfully at about half the speed
  mount_height_m: 1.2         # [C] motor-arm detacher above the floor

motor:
  rotor_inertia_kg_m2: 1.0e-3 # [C] rotor through the 10:1 gear at the output shaft (datasheet gives none)
  viscous_nm_s_rad: 0.01      # [C] gearbox drag
  coulomb_nm: 0.03            # [C] gearbox dry friction (1.9 N of wire tension at the 16 mm pulley)
  torque_limit_nm: null       # null: the motor-unit manifest's torque_peak_nm (14 N m [M])
  encoder_counts_per_rev: 163840  # [M] 14-bit encoder on the rotor, before the 10:1 gear; null: exact
  feedback_latency_s: 0.0005  # [C] sampling to reply inside the motor; bus latency is the bus's
  velocity_noise_rad_s: 0.002 # [C] white noise on the reported velocity (the firmware's differentiated encoder)
  initial_angle_spread_rad: 3.141592653589793  # [C] shaft angles at power-up: uniform in ± this
  thermal:                    # winding temperature from I²R losses (ground truth; see plant docs)
    ambient_c: 25.0
    torque_constant_nm_a: 0.875     # [M] 14 N m peak at the 16 A current limit
    winding_resistance_ohm: 0.8     # [C]
    thermal_resistance_k_w: 2.0     # [C] ≈ 50 K rise at the 5 N m rated torque [M]
    time_constant_s: 600.0          # [C]

wire:
  axial_stiffness_n: 28000.0  # EA: 1000 N tensile strength [P] at ~3.5 % elongation at break [V];
                              #     stiffness EA / free length (relay + in-module path + Bowden), kept as the pose changes
  loss_time_s: 0.0004         # [C] Kelvin-Voigt damping c = k·t of the wire (see physics.integrator)
  diameter_m: 0.001           # [P] Wire Detach Unit table
  pulley_width_m: 0.010       # [P] ten wraps per layer: the radius grows 1 mm per layer
  radius_growth: true         # the winding radius grows with the wound length (see the line above)
  wound_at_attach_m: 0.5      # [C] wire on the pulley when a module is attached
  capacity_m: 3.768           # [P] maximum winding length allowing for radius variation
  relay_length_m: 0.05        # [C] wire between the winding pulley and the detacher's relay point
  slack_at_attach_m: 0.003    # [C] a fresh module's wires hang slightly slack
  bowden_length_m: null       # null: 1.2 × the arm's detacher-to-ee_mount distance at rest

wdu:                          # Wire Detach Unit: friction between input and output tension
  friction_n: 0.5             # [C] the constant part, small: the unit's bearings unloaded
  friction_per_tension: 0.0605  # [P] fitted so that the whole band, with the gearbox's 1.9 N, averages
                              #     ±16 N over the paper's 0-450-0 N cycle: 0.5 + 1.9 + 0.0605·225 ≈ 16
  pulley_inertia_kg_m2: 1.0e-5  # [C] pulley, shaft and feature (reflected mass r⁻²·I ≈ 40 g)

engage:                       # convex-concave features (see dwd_sim/engagement.py); engaged, a hard lock
  motor_arm: {lobes: 1, capture_speed_rad_s: 3.0, backlash_rad: 0.005}  # [P] ~10 s: four paths at ~0.5 rad/s;
                                                                        # [C] 0.3° play (0.08 mm at the pulley)
  arm_ee: {lobes: 6, capture_speed_rad_s: 3.0, backlash_rad: 0.005}     # [P] ~1 s: one path at ~0.5 rad/s; [C] play

joints:
  enforce_assumed: []         # modules whose `coupling: assumed` joints the plant ties to their master
                              #     as a linkage would (an equality per joint, as for `rigid`): with
                              #     [continuum_arm] the estimator's equal-angle assumption is exactly true.
                              #     [] (default): those joints move on their own, as on the robot

objects:                      # placed where the gripper's grasp site is at the given arm pose
  replace_on_attach: true     # re-place them whenever an end-effector is attached
  box:
    shape: box
    size_m: [0.017, 0.017, 0.017]   # half sizes: 34 mm cube, fits the open three-finger hand
    mass_kg: 0.05
    friction: 0.8
    at: {rigid_arm: {shoulder: 0.0, elbow: 0.0}, continuum_arm: {pitch: 0.0, yaw: 0.0, extension: 0.0}}
  cylinder:
    shape: cylinder
    size_m: [0.012, 0.04]           # radius, half height: a stick of glue [P]
    mass_kg: 0.03
    friction: 0.8
    at: {rigid_arm: {shoulder: 0.35, elbow: -0.35}, continuum_arm: {pitch: 0.05, yaw: 0.0, extension: 0.0}}

as_built:                     # the robot as built (dwd_sim/as_built.py): the plant drawn away from its
                              # description, within these tolerances (uniform in ± each, or in the range),
                              # fixed by the seed; the estimator knows none of it. `--as-built SEED` picks
                              # another robot; `--exact-model` (or `as_built: none`) is the description
                              # itself, for studies only: no published figure is a matched-model one.
  seed: 0                     # the default robot once robots are as built by default (not yet: see
                              #     dwd_sim/sim_config.py AS_BUILT_BY_DEFAULT)
  routing_point_m: 0.0015     # [C] how far each routing point lies off its place, the winding point (the
                              #     wire's first point, at the detacher) too: a printed part's hole ±0.3 mm,
                              #     and the wire bears on either side of its 2-3 mm guide hole or relay pulley
  link_length: 0.01           # [C] each link's offset from its parent: 2.5 mm on the 0.25 m link, printed
                              #     and screwed parts stacked up
  joint_offset: 0.01          # [C] both stops of each joint turned together by this share of its range
                              #     (0.9° on the rigid arm's shoulder): where the stop block sits on the
                              #     shaft, so the calibration pose is off by as much
  winding_radius: 0.02        # [C] each pulley: ±0.3 mm on the 16 mm radius, its machining and how the
                              #     first layer of the 1 mm wire beds in (the paper models it as fixed)
  radius_growth: 0.1          # [C] 9-11 wraps per layer on the 10 mm pulley [P]: the growth per radian
  mass: 0.15                  # [C] each link's mass (and inertia): infill, screws and cables the CAD lacks
  com: 0.15                   # [C] each centre of mass, per axis, by this share of its distance from the joint
  wire_ea: 0.30               # [C][V] each wire's EA: the modulus spread of Vectran datasheets and a braid's
                              #     bedding-in (softer until it has been loaded: constructional stretch)
  wire_length_m: 0.002        # [C] each wire tied ±2 mm off its length at attach (hand-tied knots): the slack
  friction_scale: [1.0, 2.0]  # [P][C] × each Wire Detach Unit's band (±16 N measured on one unit [P]) and
                              #     each gearbox's dry friction: another unit's bearings, wear, lubricant
  feedback_latency_s: [0.0005, 0.002]  # [C] the motors' sampling-to-reply latency: firmware, filtering
