"""Simulated RS00 firmware behind python-can, so the runtime runs unchanged without hardware.

- `firmware.SimMotor`: one motor's firmware, `handle(frame, now_s) -> [(delay_s, frame)]`,
  with fault hooks in `SimMotor.faults` (stop_replying, reply_delay_s,
  set_fault_bit, overheat, corrupt_next).
- `sim_unit.SimUnit`: the motors of one unit, one plant and the simulated
  clock; `can_interface.SimBus`: a python-can interface around it in the caller's
  process (lock-step or real-time clock), registered as `dwd-sim-inproc`.
- `server.SimServer` (`dwd sim serve`): the unit and its plant in their own process, on
  an AF_UNIX socket; `client.SimClientBus` is the `dwd-sim` interface the host opens on
  it (`open_bus("sim")` starts the server as a child); `can_interface.SimBus` is the unit
  in the caller's process (`dwd-sim-inproc`, `open_bus("sim-inproc")`) for tests.
- `threaded.ThreadedFirmware`: the same unit serving python-can's `virtual`
  bus from its own thread, to test the driver against a concurrent peer.

The plant hook: anything that implements `plant.MotorPlant` -

    motor_state() -> (angle_rad, velocity_rad_s)   # arrays, multi-turn, per motor
    apply_law(law: plant.MitLaw) -> None           # each motor's MIT law until the next
    advance(dt_s: float) -> None                   # ... run at the plant's own rate
    motor_temperature_c() -> np.ndarray            # optional: replaces the firmware's heat model

made by a `plant.PlantFactory`, `factory(motor_ids, rng) -> MotorPlant`, given either
per bus, `can.Bus(interface="dwd-sim-inproc", plant_factory=factory)`, by name
(`plant="mujoco"`, with `sim_config=` and `generated=`), or per channel,
`plant.register_plant("motor_unit", factory)` before opening an in-process bus.
The default plant is `simple_load.SimpleLoad` (inertia, friction, a spring-like wire);
`mujoco_plant.MujocoPlant` is the robot (its motors' actuators and encoders:
`rotors`). The firmware decides each motor's law, its limits, temperature and
faults; the plant evaluates the law at its own fixed rate (never once per host
tick) and moves. `measure` holds the bench procedures that `python -m dwd_sim
characterise` and the tests use; `truth` the ground truth.
"""
