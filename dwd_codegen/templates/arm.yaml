# A new arm, written by `dwd new arm NAME`: a 1-DOF pendulum on an antagonistic
# pair of wires that passes `dwd check` and attaches as it is. Edit it into
# your module, running `dwd check` after each change (docs/modules.md says
# what it checks and what its messages mean):
# - masters: the joints the controller drives, with their ranges (rad or m);
# - links: each in its parent's frame (`base`: the detacher, z up, gravity −z),
#   with the joints that move it and its mass;
# - wires: routing points from the detacher to the anchor, one detacher slot
#   each (slots with a motor in motor_unit.yaml); every master needs a wire or
#   a spring pulling each way at every pose;
# - ee_mount: where an end-effector sits and the slot its wire runs through;
# - calibration: a pose on the stops the tensions press it onto (joint_limit)
#   is exact; one left to gravity settles within the wires' friction;
# - control: the response (bandwidth, damping ratio, integral time) and the
#   QP's lambda (large enough that little of the torque goes unmet).
name: NAME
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
