# A spring-return hook end-effector written for the tests (not shipped): one
# finger about y curled by one wire and opened by a preloaded torsion spring.
name: hook
kind: end_effector
masters:
  - {name: curl, type: revolute, range: [0.0, 1.2]}
links:
  - name: finger
    parent: base
    pos: [0, 0, -0.04]
    joints:
      - {master: curl, type: revolute, axis: [0, 1, 0], damping: 0.02,
         spring: {stiffness: 0.5, rest: -0.8}}   # 0.4 N m open at the stop, 1.0 N m curled
    mass: {kg: 0.03, com: [0, 0, -0.03], inertia: [1.0e-5, 1.0e-5, 2.0e-6]}
wires:
  - name: w_curl
    path:
      - {link: base, pos: [0, 0, 0]}            # leaves the arm-ee detacher
      - {link: base, pos: [-0.02, 0, -0.03]}    # pulley beside the finger's axis
      - {link: finger, pos: [-0.02, 0, -0.03]}  # anchor on the finger
tension_limit_n: {min: 5.0, max: 120.0}
calibration:
  method: joint_limit            # the spring holds the finger open on its stop
  q0: {curl: 0.0}
  tension_n: 5
  settle_s: 1.0
control:
  bandwidth_hz: 3.0
  damping_ratio: 0.9
  motor_kd_nm_s_rad: 0.3     # the motor damps its rotor ringing on the long Bowden wire
  min_ticks_per_cycle: 30
  integral_time_s: 0.5       # the Wire Detach Units' friction (two on this wire) is 4-8 N
  i_limit: 0.5               # N m
  lambda: 1.0e6
  modes: [position, tension]
  estimator:
    rel_tol: 1.0e-9
    max_iter: 30
    # most of the wire is the carrying arm's Bowden cable (about 0.3 m on the test arms)
    wire_stretch: {axial_stiffness_n: 28000.0, extra_length_m: 0.35}
