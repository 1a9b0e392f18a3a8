# A 2-DOF pan-tilt arm written for the tests (not shipped): yaw about the
# vertical axis, pitch below it, three wires. Each wire's first segment runs
# helically from the detacher to the pan link (a quarter turn around the yaw
# axis), so it turns the yaw: w_yaw one way, w_up and w_down the other. Below
# the pan link w_up and w_down pass either side of the pitch axis. Each first
# runs 0.15 m down a post: a wire of a few centimetres rings on its motor in
# the simulator (very stiff: EA over its free length).
name: pan_tilt_arm
kind: arm
masters:
  - {name: yaw, type: revolute, range: [-0.6, 0.6]}
  - {name: pitch, type: revolute, range: [-0.5, 0.5]}
links:
  - name: pan
    parent: base
    pos: [0, 0, -0.03]
    joints:
      - {master: yaw, type: revolute, axis: [0, 0, 1], damping: 0.03}
    mass: {kg: 0.15, com: [0, 0, -0.05], inertia: [0.0002, 0.0002, 0.0001]}
  - name: tilt
    parent: pan
    pos: [0, 0, -0.10]
    joints:
      - {master: pitch, type: revolute, axis: [0, 1, 0], damping: 0.03}
    mass: {kg: 0.25, com: [0, 0, -0.08], inertia: [0.0005, 0.0005, 0.0001]}
wires:
  - name: w_yaw                  # helical: turns yaw −
    slot: 0
    path:
      - {link: base, pos: [0.03, 0, 0.15]}        # down a post on the detacher
      - {link: base, pos: [0.03, 0, 0]}
      - {link: pan, pos: [0, 0.03, 0]}
  - name: w_up                   # helical the other way (yaw +), then left of pitch (pitch +)
    slot: 1
    path:
      - {link: base, pos: [-0.03, 0, 0.15]}        # down a post on the detacher
      - {link: base, pos: [-0.03, 0, 0]}
      - {link: pan, pos: [0, 0.03, -0.005]}
      - {link: pan, pos: [-0.03, 0, -0.08]}
      - {link: tilt, pos: [-0.03, 0, -0.03]}
  - name: w_down                 # helical (yaw +), then right of pitch (pitch −)
    slot: 2
    path:
      - {link: base, pos: [0, 0.03, 0.15]}        # down a post on the detacher
      - {link: base, pos: [0, 0.03, 0]}
      - {link: pan, pos: [0.03, 0, -0.005]}
      - {link: pan, pos: [0.03, 0, -0.08]}
      - {link: tilt, pos: [0.03, 0, -0.03]}
ee_mount: {link: tilt, pos: [0, 0, -0.08], wire_slot: 3}
calibration:
  method: joint_limit            # w_yaw turns yaw, w_down tilts pitch onto their lower stops
  q0: {yaw: -0.6, pitch: -0.5}
  tension_n: {w_yaw: 60, w_up: 5, w_down: 25}
  settle_s: 1.5
control:
  bandwidth_hz: 3.0
  damping_ratio: 0.9
  motor_kd_nm_s_rad: 0.3
  min_ticks_per_cycle: 16
  integral_time_s: 1.0
  i_limit: 1.0
  lambda: 1.0e6
  estimator:
    rel_tol: 1.0e-9
    max_iter: 30
    wire_stretch: {axial_stiffness_n: 28000.0, extra_length_m: 0.05}
