# The shared motor-unit: four RobStride RS00 motors behind the motor-arm detacher.
# From the paper: four RS00 QDD motors, 16 mm winding radius, 450 N maximum wire
# tension, up to six Wire Detach Units on one detacher. From the RS00 manual:
# 14 N m peak and 5 N m rated torque (the paper says 15 N m peak), host id 0xFD.
# Chosen here (the paper gives none): CAN ids 1-4, winding directions, the 5 N
# minimum tension that keeps wires taut, the slot-to-motor map, canTimeout.
name: motor_unit
kind: motor_unit
host_id: 0xFD
can_timeout_ms: 200        # a motor drops to reset mode 0.2 s after the host goes silent
reply_deadline_ms: 3.0     # a tick waits this long for the 4 replies: 8 frames take 1.05-1.28 ms,
                           # a USB adapter adds ~1 ms, the host's receive path ~0.3-0.5 ms
winding_radius_m: 0.016
torque_limit_nm: {peak: 14.0, rated: 5.0}
tension_limit_n: {min: 5.0, max: 450.0}
# Rotor and gear as the wire sees them, at the output shaft: the RS00 datasheet gives
# none; 1e-3 kg m² is the figure the simulator was built with (dwd_sim/default_sim.yaml).
# Through the 16 mm radius that is 3.9 kg on every wire: the controller's inertia model
# M(q) includes it, J/r² GᵀG, and for the grippers it outweighs the links.
rotor_inertia_kg_m2: 1.0e-3
# The fault reactions (runtime/robot/safety.py): what sends a module to FREE (zero tension). Every
# key is optional (these are the defaults); a body module's YAML may set the per-module ones
# (overtension_*, max_residual_m, estimator_ticks, tension_step_s, limit_margin, saturation_*,
# stall_share) for itself.
safety:
  missing_reply_ticks: 3      # a motor silent this many ticks in a row: its modules FREE
  bus_silence_s: 0.02         # every motor silent together (the bus or this computer): FREE after this
  max_temperature_c: 90.0     # a motor hotter than this (the RS00 cuts out later): FREE
  overtension_margin_n: 30.0  # measured tension (τ − J·dω/dt)/r above f_max by this much ...
  overtension_ticks: 3        # ... this many ticks in a row: that module FREE
  max_residual_m: 0.005       # wire lengths no pose explains (a slip or a break) ...
  estimator_ticks: 3          # ... or no convergence, this many ticks in a row: FREE
  tension_step_s: 0.05        # both allow the stretch of a tension applied this recently (a step)
  limit_margin: 0.05          # q̂ pinned at a limit, the pose beyond it by this share of the range
  saturation_unmet: 0.5       # τ_ref unmet by more than this (N m or N) ...
  saturation_warn_s: 1.0      # ... for this long: a warning, counted
  stall_share: 0.2            # so is q̂ this share of a range from q_ref at rest, τ_ref met
motors:
  - {name: m1, can_id: 1, sign: 1, model: RS00}
  - {name: m2, can_id: 2, sign: -1, model: RS00}   # mounted mirrored: winds the other way
  - {name: m3, can_id: 3, sign: 1, model: RS00}
  - {name: m4, can_id: 4, sign: -1, model: RS00}   # drives the end-effector wire
motor_arm_detacher:
  slots:                    # six Wire Detach Units around the detacher, 60° each
    - {slot: 0, motor: m1}
    - {slot: 1, motor: m2}
    - {slot: 2, motor: m3}
    - {slot: 3, motor: m4}
    - {slot: 4, motor: null}   # spare: no motor behind it
    - {slot: 5, motor: null}
