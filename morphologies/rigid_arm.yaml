# 2-DOF rigid arm (paper: Rigid Arm Design). Shoulder and elbow rotate about y;
# the arm hangs down (−z) from the motor-arm detacher. Three wires run from
# detacher slots through relay points on link 1 to link 2; the end-effector
# wire runs through a Bowden cable to the arm-ee detacher at the tip.
# From the paper: joint ranges, three wires to link 2, 450 N maximum tension.
# Chosen here (the paper gives none): link lengths 0.25 m and 0.20 m, masses,
# every routing point (found by a search for the largest margin with which the
# three wires positively span both joint torques over the whole range: about
# 9° of angular margin and ≥ 23 mm moment arm at the worst pose), gains.
name: rigid_arm
kind: arm
masters:
  - {name: shoulder, type: revolute, range: [-pi/4, pi/4]}
  - {name: elbow, type: revolute, range: [-0.6, pi/4]}
links:
  - name: link1
    parent: base
    pos: [0, 0, -0.08]          # shoulder axis 8 cm below the detacher
    joints:
      - {master: shoulder, type: revolute, axis: [0, 1, 0], damping: 0.05}
    mass: {kg: 0.40, com: [0, 0, -0.12], inertia: [0.0025, 0.0025, 0.0002]}
  - name: link2
    parent: link1
    pos: [0, 0, -0.25]          # elbow axis at the end of link 1
    joints:
      - {master: elbow, type: revolute, axis: [0, 1, 0], damping: 0.03}
    mass: {kg: 0.30, com: [0, 0, -0.10], inertia: [0.0012, 0.0012, 0.0001]}
wires:
  - name: w_a                    # left of both joints: pulls shoulder + and elbow +
    slot: 0
    path:
      - {link: base, pos: [-0.056, 0, 0]}
      - {link: link1, pos: [-0.049, 0, -0.028]}    # relay below the shoulder
      - {link: link1, pos: [-0.022, 0, -0.229]}    # relay above the elbow
      - {link: link2, pos: [-0.039, 0, -0.101]}
  - name: w_b                    # right of both joints: pulls shoulder − and elbow −
    slot: 1
    path:
      - {link: base, pos: [0.055, -0.012, 0]}
      - {link: link1, pos: [0.024, -0.012, -0.004]}
      - {link: link1, pos: [0.036, -0.012, -0.242]}
      - {link: link2, pos: [0.019, -0.012, -0.145]}
  - name: w_c                    # crosses inside link 1: shoulder −, elbow +
    slot: 2
    path:
      - {link: base, pos: [0.043, 0.012, 0]}
      - {link: link1, pos: [0.026, 0.012, -0.003]}
      - {link: link1, pos: [-0.026, 0.012, -0.246]}
      - {link: link2, pos: [-0.011, 0.012, -0.122]}
ee_mount: {link: link2, pos: [0, 0, -0.20], wire_slot: 3}
# The tension QP's lower bound. A wire the motion shortens is wound in against its Wire Detach
# Unit's and gearbox's friction: (0.5 + 0.0605·f) + 1.9 N at the paper's band, up to twice it
# on a robot as built (dwd_sim/default_sim.yaml: 4.75 + 0.12·f N). At the motor-unit's 5 N the
# wire then arrives with nothing: on robots 0-4 w_a and w_c went slack (true tension 0) for
# 5-16 % of CONTROL (`dwd demo --as-built N --json`, health.rigid_arm.slack_share). 10 N
# leaves 4 N at twice the paper's friction to wind the rotor in with.
tension_limit_n: {min: 10.0, max: 450.0}
# The residual limit from what the model error explains (issue 19, docs/safety.md): twice the
# largest residual a healthy as-built robot (robots 0-4, friction up to twice the paper's)
# showed where the monitor checks it, rounded up to 0.5 mm, never under 1 mm; measured with
#   dwd demo --as-built N --json      (health.<module>.residual_mm.max, N = 0..4)
# Largest healthy residual: 2.34 mm (robot 4; robots 0-3 1.46-1.90 mm, the range's corners
# 1.16 mm on robot 0): the routing points 1.5 mm off leave lengths no pose of the described
# arm explains. Twice that, rounded up: 5 mm, the motor-unit's default, now argued.
safety: {max_residual_m: 0.005}
calibration:
  method: joint_limit           # w_b pulls both joints onto their lower stops
  q0: {shoulder: -pi/4, elbow: -0.6}
  # w_b's moment arm at q0 is about 11 mm against 1.14 N m of gravity on the shoulder,
  # and the Wire Detach Units' friction works against it on the way down: `dwd check`
  # needs at least 142 N on w_b with w_a and w_c taut at 5 N; 160 N leaves a margin.
  # w_a and w_c are wound in on the way: at 5 N they arrive slack at twice the paper's friction
  # (the minimum tension's argument above), so they calibrate at the 10 N minimum.
  tension_n: {w_a: 10, w_b: 160, w_c: 10}
  settle_s: 2.0
control:
  # Gains as a closed-loop response: τ = M(q̂)(ω²e + 2ζω ė + ∫), M the arm's inertia with
  # the rotors. The rotors ring on the elastic wires at about 19 Hz and the links swing on
  # them at 11-30 Hz; the host, one tick late, cannot damp that (with pure torque commands
  # this arm is unstable at any bandwidth below 250 Hz), so the motors do it themselves:
  # the RS00's MIT Kd about the planned wire speed (plus the correction ω/2ζ·e), evaluated
  # by the motor at its own rate. Critical damping of a rotor (J/r² = 3.9 kg) on its wire
  # (EA/0.45 m) is about 0.25 N m s/rad. With 0.4 the loop holds 4 Hz from 100 Hz to 1 kHz
  # and 3.7 Hz at 50 Hz (runtime/control/stability.py's elastic model; tests/test_stability.py).
  bandwidth_hz: 4.0
  damping_ratio: 0.9
  motor_kd_nm_s_rad: 0.4
  min_ticks_per_cycle: 16    # 4 Hz from 64 Hz up, 3.1 Hz at 50 Hz
  integral_time_s: 1.0       # T_i of the integral action
  i_limit: {shoulder: 2.0, elbow: 2.0}   # N m: anti-windup bound of Ki∫e
  lambda: 1.0e7                          # weight of unmet torque against ‖f‖² in the QP
  estimator:
    rel_tol: 1.0e-9          # step tolerance, a fraction of each joint's range
    max_iter: 30
    # Vectran stretches f·L/EA under tension: up to 7 mm at 450 N on the ~0.45 m of wire
    # (0.05 m between pulley and detacher, then the path). EA from the 1000 N strength at
    # ~3.5 % elongation; the tension is the commanded one, which the Wire Detach Unit's
    # ±16 N friction blurs by ±0.26 mm. Remove the key to take the wires as stiff.
    wire_stretch: {axial_stiffness_n: 28000.0, extra_length_m: 0.05}
