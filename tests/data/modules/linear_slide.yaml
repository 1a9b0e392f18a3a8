# A 1-DOF linear slide arm written for the tests (not shipped): a carriage on
# a horizontal rail (x), pulled left and right by two wires; gravity is across
# the rail, so it rests with no force at every pose.
name: linear_slide
kind: arm
masters:
  - {name: travel, type: prismatic, range: [-0.04, 0.04]}
links:
  - name: carriage
    parent: base
    pos: [0, 0, -0.05]
    joints:
      - {master: travel, type: prismatic, axis: [1, 0, 0], damping: 3.0}
    mass: {kg: 0.25, com: [0, 0, -0.02], inertia: [0.0002, 0.0002, 0.0002]}
wires:
  - name: w_left                 # pulls the carriage toward −x
    slot: 0
    path:
      - {link: base, pos: [-0.02, 0, 0]}
      - {link: base, pos: [-0.20, 0, -0.05]}     # pulley beyond the rail's left end
      - {link: carriage, pos: [-0.02, 0, 0]}
  - name: w_right                # pulls it toward +x
    slot: 1
    path:
      - {link: base, pos: [0.02, 0, 0]}
      - {link: base, pos: [0.20, 0, -0.05]}      # pulley beyond the right end
      - {link: carriage, pos: [0.02, 0, 0]}
ee_mount: {link: carriage, pos: [0, 0, -0.04], wire_slot: 3}
calibration:
  method: joint_limit            # w_left draws the carriage onto its left stop
  q0: {travel: -0.04}
  tension_n: {w_left: 15, w_right: 5}
  settle_s: 1.5
control:
  bandwidth_hz: 3.0
  damping_ratio: 0.9
  motor_kd_nm_s_rad: 0.3
  min_ticks_per_cycle: 16
  integral_time_s: 1.0
  i_limit: 5.0
  lambda: 1.0e4
  estimator:
    rel_tol: 1.0e-9
    max_iter: 30
    wire_stretch: {axial_stiffness_n: 28000.0, extra_length_m: 0.05}
