"""The `control:` section of a body module: rate-independent gains, QP weights, estimator options.

Gains are given as a closed-loop response, not as Kp/Kd numbers: per master a
natural frequency (`bandwidth_hz`), a damping ratio and an integral time. The
runtime turns them into torques with the module's own inertia at the current
pose (τ = M(q̂)(ω² e + 2ζω ė) + …), so one description behaves the same on
every module and at every control rate, and it caps the bandwidth to
`rate / min_ticks_per_cycle` so a slow loop stays stable (see
`runtime/control/gains.py` and `runtime/control/stability.py`).
"""

from __future__ import annotations

from dataclasses import dataclass

from dwd_codegen.schema import Reader

DEFAULT_REL_TOL = 1e-9  # estimator step tolerance, relative to each master's range
DEFAULT_MAX_ITER = 30
DEFAULT_DAMPING = 1.0
DEFAULT_TICKS_PER_CYCLE = 30.0
MAX_BANDWIDTH_HZ = 100.0  # beyond any wire-driven module; a larger number is a unit slip
MAX_MOTOR_KD = 5.0  # N m s/rad: the RS00's MIT Kd range (the runtime checks its motors' own)
_OLD_GAINS = {"kp", "kd", "ki"}


@dataclass(frozen=True)
class WireStretch:
    """Wire elasticity the estimator models: stretch f·(extra + H(q))/EA under tension f."""

    axial_stiffness_n: float  # EA of the wire
    extra_length_m: float     # wire under tension outside the module's path (relay, Bowden)


@dataclass(frozen=True)
class Control:
    bandwidth_hz: tuple[float, ...]       # per master: closed-loop natural frequency wanted
    damping_ratio: tuple[float, ...]
    integral_time_s: tuple[float | None, ...]  # None: no integral action on that master
    min_ticks_per_cycle: float            # the bandwidth never exceeds rate / this
    motor_kd_nm_s_rad: float              # the motors' own damping about the planned wire speed
    i_limit: tuple[float, ...]
    lam: tuple[float, ...]
    est_rel_tol: float
    est_max_iter: int
    wire_stretch: WireStretch | None      # None: the estimator takes the wires as inextensible
    radius_growth_m_per_rad: float        # winding radius growth per radian wound (0: constant)
    modes: tuple[str, ...]
    tension_levels_n: tuple[float, ...]
    width_open_m: float | None    # jaw width at master 0 (width mode)
    width_per_master: float       # d(width)/d(master 0)
    max_speed: tuple[float, ...] | None  # per master: peak speed of a target move

    def estimator_tol(self, ranges: tuple[float, ...]) -> tuple[float, ...]:
        """The estimator's step tolerance per master, in its own unit (rad or m)."""
        return tuple(self.est_rel_tol * span for span in ranges)


def per_master(r: Reader, names: list[str], minimum: float = 0.0, positive: bool = False,
               maximum: float | None = None, unit: str = "") -> tuple[float, ...]:
    """A value given once for every master, or as a mapping master → value."""
    if isinstance(r.value, dict):
        r.mapping(set(), set(names))
        return tuple(r.get(n).number(minimum=minimum, positive=positive, maximum=maximum,
                                     unit=unit) for n in names)
    value = r.number(minimum=minimum, positive=positive, maximum=maximum, unit=unit)
    return (value,) * len(names)


def read_control(r: Reader, names: list[str], kind: str) -> Control:
    allowed = {"damping_ratio", "integral_time_s", "min_ticks_per_cycle", "i_limit",
               "estimator", "max_speed", "motor_kd_nm_s_rad"} | _OLD_GAINS | (
        {"modes", "tension_levels_n", "width"} if kind == "end_effector" else set())
    r.mapping(allowed, {"bandwidth_hz", "lambda"})
    for old in sorted(_OLD_GAINS & set(r.value if isinstance(r.value, dict) else ())):
        r.get(old).fail("Kp/Kd/Ki gains are no longer given: they depend on the control rate. "
                        "Give bandwidth_hz, damping_ratio and integral_time_s per master "
                        "(the runtime computes the torques from the module's inertia); "
                        "`dwd migrate FILE` computes them from these gains")
    zero = (0.0,) * len(names)
    integral: tuple[float | None, ...] = (None,) * len(names)
    if r.has("integral_time_s"):
        integral = per_master(r.get("integral_time_s"), names, positive=True, unit="s")
    i_limit = per_master(r.get("i_limit"), names) if r.has("i_limit") else zero
    if r.has("integral_time_s") and not any(i_limit):
        r.get("integral_time_s").fail("integral action with i_limit 0 does nothing: the "
                                      "integrator is clamped to ±i_limit; give i_limit too")
    stretch, growth, tol, max_iter = _estimator(r)
    modes, levels, width_open, width_slope = _end_effector(r, kind)
    return Control(
        bandwidth_hz=per_master(r.get("bandwidth_hz"), names, positive=True,
                                maximum=MAX_BANDWIDTH_HZ, unit="Hz"),
        damping_ratio=per_master(r.get("damping_ratio"), names, positive=True, maximum=10.0)
        if r.has("damping_ratio") else (DEFAULT_DAMPING,) * len(names),
        integral_time_s=integral,
        min_ticks_per_cycle=r.get("min_ticks_per_cycle").number(minimum=2.0)
        if r.has("min_ticks_per_cycle") else DEFAULT_TICKS_PER_CYCLE,
        motor_kd_nm_s_rad=r.get("motor_kd_nm_s_rad").number(
            minimum=0.0, maximum=MAX_MOTOR_KD, unit="N m s/rad")
        if r.has("motor_kd_nm_s_rad") else 0.0,
        i_limit=i_limit, lam=per_master(r.get("lambda"), names, positive=True),
        est_rel_tol=tol, est_max_iter=max_iter, wire_stretch=stretch,
        radius_growth_m_per_rad=growth, modes=modes, tension_levels_n=levels,
        width_open_m=width_open, width_per_master=width_slope,
        max_speed=per_master(r.get("max_speed"), names, positive=True)
        if r.has("max_speed") else None)


def _estimator(r: Reader) -> tuple[WireStretch | None, float, float, int]:
    """`estimator:` step tolerance, iteration limit and the optional model terms."""
    tol, max_iter, stretch, growth = DEFAULT_REL_TOL, DEFAULT_MAX_ITER, None, 0.0
    if not r.has("estimator"):
        return stretch, growth, tol, max_iter
    e = r.get("estimator")
    e.mapping({"rel_tol", "max_iter", "wire_stretch", "radius_growth_m_per_rad", "tol"})
    if e.has("tol"):
        e.get("tol").fail("replaced by rel_tol, a fraction of each master's range (default "
                          f"{DEFAULT_REL_TOL:g}): one number in rad and m fits no module; "
                          "`dwd migrate FILE` rewrites it")
    if e.has("rel_tol"):
        tol = e.get("rel_tol").number(minimum=1e-12, maximum=1e-3)
    if e.has("max_iter"):
        max_iter = e.get("max_iter").integer(1, 1000)
    if e.has("wire_stretch"):
        w = e.get("wire_stretch")
        w.mapping(set(), {"axial_stiffness_n", "extra_length_m"})
        stretch = WireStretch(w.get("axial_stiffness_n").number(positive=True, unit="N"),
                              w.get("extra_length_m").number(minimum=0.0, maximum=20.0,
                                                             unit="m"))
    if e.has("radius_growth_m_per_rad"):
        growth = e.get("radius_growth_m_per_rad").number(minimum=0.0, maximum=1e-3,
                                                         unit="m/rad")
    return stretch, growth, tol, max_iter


def _end_effector(r: Reader, kind: str) -> tuple[tuple[str, ...], tuple[float, ...],
                                                 float | None, float]:
    modes: tuple[str, ...] = ("position",)
    levels: tuple[float, ...] = ()
    if kind == "end_effector":
        modes = tuple(m.string(("tension", "width", "position")) for m in r.get("modes").items()
                      ) if r.has("modes") else ("tension",)
        levels = tuple(v.number(minimum=0.0, unit="N") for v in r.get("tension_levels_n").items()
                       ) if r.has("tension_levels_n") else ()
    width_open, width_slope = None, 0.0
    if r.has("width"):
        w = r.get("width")
        w.mapping(set(), {"open_m", "per_master"})
        width_open = w.get("open_m").number(positive=True, unit="m")
        width_slope = w.get("per_master").number()
        if width_slope == 0:
            w.get("per_master").fail("must be non-zero: the width has to change with the master")
    if "width" in modes and width_open is None:
        r.get("modes").fail("width mode needs control.width: {open_m, per_master}")
    return modes, levels, width_open, width_slope
