"""Model and data: a loaded module is immutable, each ControlStep has its own buffers,
and an unloaded module can no longer be called into (no segfault, one-line error)."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest

from runtime.control.control_step import ControlStep
from runtime.core.errors import DwdError
from runtime.model.module import CompiledModule
from runtime.model.wiring import resolve_wiring
from tests.conftest import ARMS, ROOT


def _state(compiled, module) -> ControlStep:
    return ControlStep(module, resolve_wiring(compiled["motor_unit"].unit, module.body),
                       period_s=0.002)


@pytest.mark.parametrize("name", ARMS)
def test_two_states_of_one_module_share_nothing(name, compiled):
    module = compiled[name]
    a, b = _state(compiled, module), _state(compiled, module)
    assert a.l0 is not b.l0 and a.q_ref is not b.q_ref
    a.calibrate(np.full(module.n_wires, 1.0))
    b.calibrate(np.full(module.n_wires, -2.0))
    assert not np.allclose(a.l0, b.l0)
    lo, hi = module.body.q_lo, module.body.q_hi
    a.q_ref[:] = hi
    b.q_ref[:] = lo
    theta = np.full(module.n_wires, 1.0)
    out_a = {k: np.copy(v) for k, v in vars(a.tick(theta, np.zeros_like(theta), 0.002)).items()}
    b.tick(theta, np.zeros_like(theta), 0.002)
    assert not np.allclose(out_a["T_ref_nm"], b.out.T_ref_nm) or not np.allclose(
        out_a["tau_ref"], b.out.tau_ref)
    assert np.array_equal(a.q_ref, hi) and np.array_equal(b.q_ref, lo)


def test_a_state_of_an_unloaded_module_refuses_to_tick(generated, compiled):
    module = CompiledModule.load(generated / ARMS[0])
    state = _state(compiled, module)
    theta = np.zeros(module.n_wires)
    state.tick(theta, theta, 0.002)
    module.close()
    assert module.closed
    with pytest.raises(DwdError, match="unloaded"):
        state.tick(theta, theta, 0.002)
    with pytest.raises(DwdError, match="unloaded"):
        state.lengths(module.body.q_lo)


def test_tick_after_unload_is_an_error_not_a_crash_in_a_fresh_process(generated):
    code = (
        "import numpy as np\n"
        "from runtime.model.module import CompiledModule\n"
        "from runtime.control.control_step import ControlStep\n"
        "from runtime.model.wiring import resolve_wiring\n"
        "from runtime.core.errors import DwdError\n"
        f"mu = CompiledModule.load({str(generated / 'motor_unit')!r})\n"
        f"m = CompiledModule.load({str(generated / ARMS[0])!r})\n"
        "s = ControlStep(m, resolve_wiring(mu.unit, m.body), period_s=0.002)\n"
        "z = np.zeros(m.n_wires)\n"
        "m.close()\n"
        "try:\n"
        "    s.tick(z, z, 0.002)\n"
        "except DwdError as e:\n"
        "    print('refused:', e)\n")
    proc = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                          text=True, timeout=60)
    assert proc.returncode == 0, (proc.returncode, proc.stderr)
    assert proc.stdout.startswith("refused:") and "attach it again" in proc.stdout


def _open_fds() -> int:
    return len(os.listdir("/proc/self/fd"))


def _rss_kb() -> int:
    with open("/proc/self/status") as f:
        return next(int(line.split()[1]) for line in f if line.startswith("VmRSS:"))


def _mapped(path_part: str) -> int:
    with open("/proc/self/maps") as f:
        return sum(path_part in line for line in f)


def test_fifty_load_unload_cycles_leak_no_handles_mappings_or_memory(generated, compiled):
    """RSS after 50 more cycles stays within 2 MB of RSS after 10 (the first ones warm caches)."""
    theta = None
    lib_name = None

    def cycle() -> None:
        nonlocal theta, lib_name
        module = CompiledModule.load(generated / ARMS[0])
        lib_name = module.manifest["library"]
        state = _state(compiled, module)
        theta = np.zeros(module.n_wires)
        for _ in range(20):
            state.tick(theta, theta, 0.002)
        module.close()

    for _ in range(10):
        cycle()
    fds, rss, maps = _open_fds(), _rss_kb(), _mapped(lib_name)  # the session fixture holds one
    for _ in range(50):
        cycle()
    assert _open_fds() <= fds
    assert _mapped(lib_name) == maps  # every dlopen was matched by a dlclose
    grown = _rss_kb() - rss
    print(f"RSS growth over 50 attach/detach cycles: {grown} kB")
    assert grown < 2048
