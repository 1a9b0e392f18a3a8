# Continuum arm (paper: Continuum Arm Design): seven identical units, each a
# spring between two triangular plates. Pitch, yaw and axial translation of all
# seven units are slaves of three master joints: the paper's equal-angle
# assumption that makes the underactuated arm estimable. Three wires run
# through the plates' sliding points to the winding point on the last plate;
# the springs are the antagonist of the axial compression all wires share.
# From the paper: seven units, three wires, master/slave joints, 450 N tension.
# Chosen here (the paper gives none): 45 mm plate spacing, sliding points on a
# 30 mm radius at 90°/210°/330°, ±0.2 rad bending per unit, 8 mm compression
# per unit, 8 N m/rad bending and 2e4 N/m axial spring rates, a 2 mm preload
# of the axial spring against the wrapping constraint, 40 g per unit, gains.
name: continuum_arm
kind: arm
masters:
  - {name: pitch, type: revolute, range: [-0.2, 0.2]}        # per unit
  - {name: yaw, type: revolute, range: [-0.2, 0.2]}          # per unit
  - {name: extension, type: prismatic, range: [-0.008, 0.0]} # per unit; 0 = against the stop
links:
  - name: unit1
    parent: base
    pos: [0, 0, -0.045]
    joints: &unit_joints
      - {master: pitch, type: revolute, axis: [0, 1, 0], spring: {stiffness: 8.0, rest: 0.0}, damping: 0.05}
      - {master: yaw, type: revolute, axis: [1, 0, 0], spring: {stiffness: 8.0, rest: 0.0}, damping: 0.05}
      - {master: extension, type: prismatic, axis: [0, 0, -1], spring: {stiffness: 20000.0, rest: 0.002}, damping: 20.0}
    mass: &unit_mass {kg: 0.04, com: [0, 0, 0], inertia: [1.0e-5, 1.0e-5, 2.0e-5]}
  - name: unit2
    parent: unit1
    pos: [0, 0, -0.045]
    joints: *unit_joints
    mass: *unit_mass
  - name: unit3
    parent: unit2
    pos: [0, 0, -0.045]
    joints: *unit_joints
    mass: *unit_mass
  - name: unit4
    parent: unit3
    pos: [0, 0, -0.045]
    joints: *unit_joints
    mass: *unit_mass
  - name: unit5
    parent: unit4
    pos: [0, 0, -0.045]
    joints: *unit_joints
    mass: *unit_mass
  - name: unit6
    parent: unit5
    pos: [0, 0, -0.045]
    joints: *unit_joints
    mass: *unit_mass
  - name: unit7
    parent: unit6
    pos: [0, 0, -0.045]
    joints: *unit_joints
    mass: *unit_mass
wires:
  - name: w_a                  # sliding points at 90°
    slot: 0
    path:
      - {link: base, pos: [0.0, 0.03, 0]}
      - {link: unit1, pos: [0.0, 0.03, 0]}
      - {link: unit2, pos: [0.0, 0.03, 0]}
      - {link: unit3, pos: [0.0, 0.03, 0]}
      - {link: unit4, pos: [0.0, 0.03, 0]}
      - {link: unit5, pos: [0.0, 0.03, 0]}
      - {link: unit6, pos: [0.0, 0.03, 0]}
      - {link: unit7, pos: [0.0, 0.03, 0]}
  - name: w_b                  # sliding points at 210°
    slot: 1
    path:
      - {link: base, pos: [-0.025981, -0.015, 0]}
      - {link: unit1, pos: [-0.025981, -0.015, 0]}
      - {link: unit2, pos: [-0.025981, -0.015, 0]}
      - {link: unit3, pos: [-0.025981, -0.015, 0]}
      - {link: unit4, pos: [-0.025981, -0.015, 0]}
      - {link: unit5, pos: [-0.025981, -0.015, 0]}
      - {link: unit6, pos: [-0.025981, -0.015, 0]}
      - {link: unit7, pos: [-0.025981, -0.015, 0]}
  - name: w_c                  # sliding points at 330°
    slot: 2
    path:
      - {link: base, pos: [0.025981, -0.015, 0]}
      - {link: unit1, pos: [0.025981, -0.015, 0]}
      - {link: unit2, pos: [0.025981, -0.015, 0]}
      - {link: unit3, pos: [0.025981, -0.015, 0]}
      - {link: unit4, pos: [0.025981, -0.015, 0]}
      - {link: unit5, pos: [0.025981, -0.015, 0]}
      - {link: unit6, pos: [0.025981, -0.015, 0]}
      - {link: unit7, pos: [0.025981, -0.015, 0]}
ee_mount: {link: unit7, pos: [0, 0, -0.01], wire_slot: 3}
# The residual limit from what the model error explains (issue 19, docs/safety.md): twice the
# largest residual a healthy as-built robot (robots 0-4, friction up to twice the paper's)
# showed where the monitor checks it, rounded up to 0.5 mm, never under 1 mm; measured with
#   dwd demo --as-built N --json      (health.<module>.residual_mm.max, N = 0..4)
# Largest healthy residual: 0.03 mm (robot 0; three wires, three masters: only at the extension's
# stop), so the 1 mm floor.
safety: {max_residual_m: 0.001}
calibration:
  method: gravity                # hangs straight under gravity at a light tension
  q0: {pitch: 0.0, yaw: 0.0, extension: 0.0}
  tension_n: 8
  settle_s: 3.0
control:
  bandwidth_hz: 2.0          # per master, through the equal-angle model's inertia
  damping_ratio: 0.9
  integral_time_s: {pitch: 1.0, yaw: 1.0, extension: 1.0}
  min_ticks_per_cycle: 30
  i_limit: {pitch: 1.0, yaw: 1.0, extension: 0.0}
  lambda: {pitch: 1.0e5, yaw: 1.0e5, extension: 1.0e3}
  estimator:
    rel_tol: 1.0e-9
    max_iter: 30
    wire_stretch: {axial_stiffness_n: 28000.0, extra_length_m: 0.05}  # as the rigid arm's
