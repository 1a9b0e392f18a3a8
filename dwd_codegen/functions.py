"""Every CasADi function of a module, declared in one place with named inputs and outputs.

The build generates exactly this list to C, and the manifest records each
signature, so the runtime binds them from data rather than by hand.
"""

from __future__ import annotations

import casadi as ca

from dwd_codegen.control import control_functions
from dwd_codegen.model import WireModel
from dwd_codegen.spec import ModuleSpec


def module_functions(spec: ModuleSpec, model: WireModel) -> list[ca.Function]:
    q = model.q

    def fn(name: str, outputs: dict[str, ca.SX]) -> ca.Function:
        return ca.Function(name, [q], [ca.densify(v) for v in outputs.values()],
                           ["q"], list(outputs))

    return [
        fn("H", {"l": model.lengths}),
        fn("G", {"G": model.jacobian}),
        fn("tau_gravity", {"tau": model.tau_gravity}),
        fn("tau_elastic", {"tau": model.tau_elastic}),
        fn("points", {"p_module": model.points}),
        fn("joints", {"q_joint": model.joint_values}),
        fn("damping", {"D": model.damping}),
        *control_functions(model, spec.control.est_max_iter,
                           tuple(m.type for m in spec.masters)),
    ]
