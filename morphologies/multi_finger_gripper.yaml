# Three-finger gripper (paper: Multi-Fingered Gripper Design): three
# underactuated fingers of three joints each, closed by a single wire that a
# common pulley in the arm-ee detacher splits over the three fingers (each
# branch counts one third of the motor's wire travel), opened by elastic bands.
# For estimation the nine joints follow one master, `close`, with fixed
# ratios (proximal 1.0, middle 0.8, distal 0.6); the simulator lets each
# finger adapt on its own.
# Chosen here (the paper gives none): finger bases on a 30 mm radius at
# 0°/120°/240°, phalanges 40/30/25 mm, 0–1 rad closing, 0.12 N m/rad bands
# preloaded by 0.5 rad, 10 g phalanges, routing points, gains and tension levels.
name: multi_finger_gripper
kind: end_effector
masters:
  - {name: close, type: revolute, range: [0.0, 1.0]}
links:
  - name: f0_p0
    parent: base
    pos: [0.03, 0.0, -0.04]
    rpy: [0, 0, 0.0]            # finger 0 at 0°; local x points outward
    joints:
      - {master: close, type: revolute, axis: [0, 1, 0], ratio: 1.0, damping: 0.002,
         spring: {stiffness: 0.12, rest: -0.5, kind: band}}
    mass: {kg: 0.01, com: [0, 0, -0.02], inertia: [2.0e-6, 2.0e-6, 5.0e-7]}
  - name: f0_p1
    parent: f0_p0
    pos: [0, 0, -0.04]
    joints:
      - {master: close, type: revolute, axis: [0, 1, 0], ratio: 0.8, damping: 0.002,
         spring: {stiffness: 0.12, rest: -0.5, kind: band}}
    mass: {kg: 0.01, com: [0, 0, -0.015], inertia: [2.0e-6, 2.0e-6, 5.0e-7]}
  - name: f0_p2
    parent: f0_p1
    pos: [0, 0, -0.03]
    joints:
      - {master: close, type: revolute, axis: [0, 1, 0], ratio: 0.6, damping: 0.002,
         spring: {stiffness: 0.12, rest: -0.5, kind: band}}
    mass: {kg: 0.01, com: [0, 0, -0.0125], inertia: [2.0e-6, 2.0e-6, 5.0e-7]}
  - name: f1_p0
    parent: base
    pos: [-0.015, 0.025981, -0.04]
    rpy: [0, 0, 2.094395]            # finger 1 at 120°; local x points outward
    joints:
      - {master: close, type: revolute, axis: [0, 1, 0], ratio: 1.0, damping: 0.002,
         spring: {stiffness: 0.12, rest: -0.5, kind: band}}
    mass: {kg: 0.01, com: [0, 0, -0.02], inertia: [2.0e-6, 2.0e-6, 5.0e-7]}
  - name: f1_p1
    parent: f1_p0
    pos: [0, 0, -0.04]
    joints:
      - {master: close, type: revolute, axis: [0, 1, 0], ratio: 0.8, damping: 0.002,
         spring: {stiffness: 0.12, rest: -0.5, kind: band}}
    mass: {kg: 0.01, com: [0, 0, -0.015], inertia: [2.0e-6, 2.0e-6, 5.0e-7]}
  - name: f1_p2
    parent: f1_p1
    pos: [0, 0, -0.03]
    joints:
      - {master: close, type: revolute, axis: [0, 1, 0], ratio: 0.6, damping: 0.002,
         spring: {stiffness: 0.12, rest: -0.5, kind: band}}
    mass: {kg: 0.01, com: [0, 0, -0.0125], inertia: [2.0e-6, 2.0e-6, 5.0e-7]}
  - name: f2_p0
    parent: base
    pos: [-0.015, -0.025981, -0.04]
    rpy: [0, 0, 4.18879]            # finger 2 at 240°; local x points outward
    joints:
      - {master: close, type: revolute, axis: [0, 1, 0], ratio: 1.0, damping: 0.002,
         spring: {stiffness: 0.12, rest: -0.5, kind: band}}
    mass: {kg: 0.01, com: [0, 0, -0.02], inertia: [2.0e-6, 2.0e-6, 5.0e-7]}
  - name: f2_p1
    parent: f2_p0
    pos: [0, 0, -0.04]
    joints:
      - {master: close, type: revolute, axis: [0, 1, 0], ratio: 0.8, damping: 0.002,
         spring: {stiffness: 0.12, rest: -0.5, kind: band}}
    mass: {kg: 0.01, com: [0, 0, -0.015], inertia: [2.0e-6, 2.0e-6, 5.0e-7]}
  - name: f2_p2
    parent: f2_p1
    pos: [0, 0, -0.03]
    joints:
      - {master: close, type: revolute, axis: [0, 1, 0], ratio: 0.6, damping: 0.002,
         spring: {stiffness: 0.12, rest: -0.5, kind: band}}
    mass: {kg: 0.01, com: [0, 0, -0.0125], inertia: [2.0e-6, 2.0e-6, 5.0e-7]}
wires:
  - name: w_close
    branches:                    # one branch per finger from the common pulley
      - divisor: 3
        path:
          - {link: base, pos: [0, 0, -0.01]}           # common pulley
          - {link: base, pos: [0.018, 0.0, -0.035]}   # guide above finger 0
          - {link: f0_p0, pos: [-0.008, 0, -0.03]}
          - {link: f0_p1, pos: [-0.007, 0, -0.022]}
          - {link: f0_p2, pos: [-0.006, 0, -0.018]}
      - divisor: 3
        path:
          - {link: base, pos: [0, 0, -0.01]}           # common pulley
          - {link: base, pos: [-0.009, 0.015588, -0.035]}   # guide above finger 1
          - {link: f1_p0, pos: [-0.008, 0, -0.03]}
          - {link: f1_p1, pos: [-0.007, 0, -0.022]}
          - {link: f1_p2, pos: [-0.006, 0, -0.018]}
      - divisor: 3
        path:
          - {link: base, pos: [0, 0, -0.01]}           # common pulley
          - {link: base, pos: [-0.009, -0.015588, -0.035]}   # guide above finger 2
          - {link: f2_p0, pos: [-0.008, 0, -0.03]}
          - {link: f2_p1, pos: [-0.007, 0, -0.022]}
          - {link: f2_p2, pos: [-0.006, 0, -0.018]}
tension_limit_n: {min: 5.0, max: 150.0}
# The residual limit from what the model error explains (issue 19, docs/safety.md): twice the
# largest residual a healthy as-built robot (robots 0-4, friction up to twice the paper's)
# showed where the monitor checks it, rounded up to 0.5 mm, never under 1 mm; measured with
#   dwd demo --as-built N --json      (health.<module>.residual_mm.max, N = 0..4)
# Largest healthy residual: 0.22 mm (robot 2, since its estimator models the wire stretch;
# before, 0: one wire, one master, explained at every pose), so the 1 mm floor.
safety: {max_residual_m: 0.001}
calibration:
  method: joint_limit           # the bands hold the fingers fully open
  q0: {close: 0.0}
  tension_n: 5
  settle_s: 1.0
control:
  bandwidth_hz: 3.0
  damping_ratio: 0.9
  min_ticks_per_cycle: 30
  lambda: 1.0e6     # the 9 mm moment arms need it: the QP's trade-off leaves 0.2 % unmet
  modes: [tension]
  # The paper grasps by tension levels, set at the motor. A closing winds the wire in against
  # the friction of two Wire Detach Units and the gearbox, so the hand gets the level less
  # that band: (0.5 + 0.0605·T)·2 + 1.9 N at the paper's friction, twice that on an as-built
  # robot at the top of its tolerance (dwd_sim/default_sim.yaml), i.e. 0.76·T − 5.8 N. With the
  # routing points 1.5 mm off on 9 mm moment arms the fingers close unevenly (the distal
  # phalanges carry the cylinder): robot 4 held 57 N at the hand after closing at 75 N, the
  # lift dipped it to 45 N and the cylinder slipped; at 100 N it held 77 N and the cylinder
  # through the lift (true wire tension, dwd_lab's demo phase). L3 = 100 N leaves ≥ 70 N at
  # the hand at 2× friction.
  tension_levels_n: [25, 50, 100]
  # The wire is mostly the carrying arm's Bowden cable, as the parallel gripper's: at L3 its
  # stretch (about 2.5 mm at 100 N) closed q̂ onto the stop with the rest unexplained (residual
  # 1.2 mm, FREE) when the hand closed on nothing. extra_length_m as the parallel gripper's.
  estimator:
    rel_tol: 1.0e-9
    max_iter: 30
    wire_stretch: {axial_stiffness_n: 28000.0, extra_length_m: 0.69}
