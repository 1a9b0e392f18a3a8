# A 1-DOF pendulum arm written for the tests (not shipped): one link about y,
# hanging down, moved by an antagonistic pair of wires; an arm-ee detacher at
# its tip carries an end-effector through slot 3.
name: one_dof_arm
kind: arm
masters:
  - {name: swing, type: revolute, range: [-0.7, 0.7]}
links:
  - name: link1
    parent: base
    pos: [0, 0, -0.06]
    joints:
      - {master: swing, type: revolute, axis: [0, 1, 0], damping: 0.05}
    mass: {kg: 0.30, com: [0, 0, -0.10], inertia: [0.0015, 0.0015, 0.0001]}
wires:
  - name: w_left               # pulls swing +
    slot: 0
    path:
      - {link: base, pos: [-0.05, 0, 0]}
      - {link: link1, pos: [-0.03, 0, -0.02]}
      - {link: link1, pos: [-0.03, 0, -0.15]}
  - name: w_right              # pulls swing −
    slot: 1
    path:
      - {link: base, pos: [0.05, 0, 0]}
      - {link: link1, pos: [0.03, 0, -0.02]}
      - {link: link1, pos: [0.03, 0, -0.15]}
ee_mount: {link: link1, pos: [0, 0, -0.18], wire_slot: 3}
calibration:
  method: joint_limit          # w_left swings it onto its upper stop
  q0: {swing: 0.7}
  tension_n: {w_left: 40, w_right: 5}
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
