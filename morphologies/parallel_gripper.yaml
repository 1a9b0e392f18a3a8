# Parallel gripper (paper: Parallel Gripper Design): two jaws on linear
# sliders, closed by one wire from the arm-ee detacher and opened by an
# elastic band. The jaws are coupled (one master, `close`, metres each jaw
# travels inward); the wire pulls the left jaw over a bearing on the right.
# Chosen here (the paper gives none): 90 mm open span, 40 mm travel per jaw,
# the bearing position, a 400 N/m band preloaded by 20 mm (8 N at open, so the
# 5 N minimum tension cannot close it), 50 g jaws, gains and tension levels.
name: parallel_gripper
kind: end_effector
masters:
  - {name: close, type: prismatic, range: [0.0, 0.04]}
links:
  - name: jaw_left
    parent: base
    pos: [-0.045, 0, -0.05]
    joints:
      - {master: close, type: prismatic, axis: [1, 0, 0], damping: 2.0,
         spring: {stiffness: 400.0, rest: -0.02, kind: band}}
    mass: {kg: 0.05, com: [0, 0, -0.02], inertia: [2.0e-5, 2.0e-5, 1.0e-5]}
  - name: jaw_right
    parent: base
    pos: [0.045, 0, -0.05]
    joints:
      - {master: close, type: prismatic, axis: [-1, 0, 0], damping: 2.0,
         coupling: rigid}          # a rack and pinion ties the jaws together
    mass: {kg: 0.05, com: [0, 0, -0.02], inertia: [2.0e-5, 2.0e-5, 1.0e-5]}
wires:
  - name: w_close
    path:
      - {link: base, pos: [0, 0, 0]}            # leaves the arm-ee detacher
      - {link: base, pos: [0.055, 0, -0.05]}    # bearing beyond the right jaw
      - {link: jaw_left, pos: [0, 0, 0]}        # anchor on the left jaw
tension_limit_n: {min: 5.0, max: 120.0}
# The residual limit from what the model error explains (issue 19, docs/safety.md): twice the
# largest residual a healthy as-built robot (robots 0-4, friction up to twice the paper's)
# showed where the monitor checks it, rounded up to 0.5 mm, never under 1 mm; measured with
#   dwd demo --as-built N --json      (health.<module>.residual_mm.max, N = 0..4)
# Largest healthy residual: 0.25 mm (robot 4; one wire, one master: only where q̂ sits
# on a stop the as-built stop does not share), so the 1 mm floor.
safety: {max_residual_m: 0.001}
calibration:
  method: joint_limit           # the band holds the jaws fully open
  q0: {close: 0.0}
  # The band's 8 N at open must beat the wire's tension plus the friction of the two Wire
  # Detach Units it runs over and the motor's gearbox (about 3.5 N at this tension) while the
  # jaws open: `dwd check` allows at most 3.9 N. Below the 5 N control minimum on purpose.
  tension_n: 3
  settle_s: 1.0
control:
  bandwidth_hz: 3.0          # closed-loop natural frequency of the jaws (the rotor is most of
  damping_ratio: 0.9         # their inertia: 4 kg through the wire against 0.1 kg of jaws)
  min_ticks_per_cycle: 30    # bandwidth ≤ rate / 30 (1.7 Hz at 50 Hz)
  lambda: 1.0e3
  modes: [tension, width]
  width: {open_m: 0.082, per_master: -2.0}  # between the pads: origins 90 mm apart less two 4 mm pads
  tension_levels_n: [10, 30, 60]   # the paper grasps by discrete tension levels
  # Most of this wire is the carrying arm's Bowden cable: its stretch (about 1 mm at 30 N)
  # would read as 2 mm of jaw width. extra_length_m: the wire outside this module on the
  # rigid arm, relay (0.05 m) and Bowden (about 0.64 m) [C]; on a shorter arm the stretch is
  # overestimated by (0.64 − its Bowden)·f/EA, 0.3 mm at 30 N on the continuum arm.
  estimator:
    rel_tol: 1.0e-9
    max_iter: 30
    wire_stretch: {axial_stiffness_n: 28000.0, extra_length_m: 0.69}
