"""The runtime parameters a manifest carries: everything the robot computer needs from the YAML.

The runtime never reads the YAML itself (it may not even be on the robot), so
every number it uses — slots, limits, gains, calibration — is written here.
"""

from __future__ import annotations

from dwd_codegen.model import WireModel
from dwd_codegen.spec import ModuleSpec, MotorUnitSpec


def motor_unit_params(mu: MotorUnitSpec) -> dict:
    return {
        "host_id": mu.host_id,
        "can_timeout_ms": mu.can_timeout_ms,
        "reply_deadline_ms": mu.reply_deadline_ms,
        "winding_radius_m": mu.winding_radius_m,
        "torque_peak_nm": mu.torque_peak_nm,
        "torque_rated_nm": mu.torque_rated_nm,
        "tension_limit_n": {"min": mu.tension_min_n, "max": mu.tension_max_n},
        "rotor_inertia_kg_m2": mu.rotor_inertia_kg_m2,
        "motors": [{"name": m.name, "can_id": m.can_id, "sign": m.sign, "model": m.model}
                   for m in mu.motors],
        "slots": [{"slot": s, "motor": m} for s, m in mu.slots],
        "safety": dict(mu.safety),
    }


def module_params(spec: ModuleSpec, model: WireModel) -> dict:
    c, cal = spec.control, spec.calibration
    tension = None
    if spec.tension_min_n is not None:
        tension = {"min": spec.tension_min_n, "max": spec.tension_max_n}
    return {
        "masters": [{"name": m.name, "type": m.type, "lo": m.lo, "hi": m.hi}
                    for m in spec.masters],
        "wires": [{"name": w.name, "slot": w.slot} for w in spec.wires],
        "ee_mount": None if spec.ee_mount is None else {
            "link": spec.ee_mount.link, "pos": list(spec.ee_mount.pos),
            "rpy": list(spec.ee_mount.rpy), "wire_slot": spec.ee_mount.wire_slot},
        "tension_limit_n": tension,
        "calibration": {"method": cal.method, "q0": list(cal.q0),
                        "tension_n": list(cal.tension_n), "settle_s": cal.settle_s},
        "control": {"bandwidth_hz": list(c.bandwidth_hz), "damping_ratio": list(c.damping_ratio),
                    "integral_time_s": list(c.integral_time_s),
                    "min_ticks_per_cycle": c.min_ticks_per_cycle,
                    "motor_kd_nm_s_rad": c.motor_kd_nm_s_rad,
                    "i_limit": list(c.i_limit), "lambda": list(c.lam),
                    "estimator_tol": list(c.estimator_tol(tuple(m.hi - m.lo
                                                                 for m in spec.masters))),
                    "estimator_max_iter": c.est_max_iter,
                    "wire_stretch": None if c.wire_stretch is None else {
                        "axial_stiffness_n": c.wire_stretch.axial_stiffness_n,
                        "extra_length_m": c.wire_stretch.extra_length_m},
                    "radius_growth_m_per_rad": c.radius_growth_m_per_rad,
                    "modes": list(c.modes), "tension_levels_n": list(c.tension_levels_n),
                    "width": None if c.width_open_m is None else {
                        "open_m": c.width_open_m, "per_master": c.width_per_master},
                    "max_speed": None if c.max_speed is None else list(c.max_speed)},
        "point_names": list(model.point_names),
        "joint_names": list(model.joint_names),
        "links": [{"name": link.name, "parent": link.parent} for link in spec.links],
        "safety": dict(spec.safety),
    }
