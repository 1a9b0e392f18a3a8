"""What a recording costs on disk: bytes per simulated minute at 500 Hz, two modules in CONTROL.

Lock-step runs are deterministic and the writer cuts its chunks on the
timeline, so the bytes are a property of the code, not of the machine (unlike
time): the issue's figure, ≤ 15 MB per simulated minute with an arm and an
end-effector at 500 Hz, is asserted on the bytes written while both are in
CONTROL and the arm moves (the default recording rate, `--record-hz` 100).
"""

from __future__ import annotations

import pytest

from dwd_lab.bench_faults import default_modules
from dwd_lab.fault_suite import fault_sim_config
from runtime.operator.commands import execute
from runtime.session.opening import DEFAULT_RECORD_HZ, RunOptions, open_session
from tests.conftest import GENERATED
from tests.rrd_read import read_properties

pytestmark = pytest.mark.usefixtures("generated")

CONTROL_S = 8.0
MB_PER_MIN = 15.0


@pytest.mark.slow  # a recorded session of its own; the recording's content: test_session_recording
def test_a_simulated_minute_at_500_hz_with_an_arm_and_an_end_effector_fits_in_15_mb(tmp_path):
    path = tmp_path / "size.rrd"
    arm, ee = default_modules(GENERATED)
    with open_session(RunOptions(bus="sim", rate_hz=500.0, generated=GENERATED,
                                 record=path, sim_config=fault_sim_config()), []) as s:
        for name in (arm, ee):
            for line in (f"attach {name}", f"wait engaged {name} 40", f"calibrate {name}",
                         f"wait settled {name} 15", f"control {name}"):
                execute(s, line)
        rec = s.recording.rec
        assert rec.sync()
        t0, bytes0 = s.loop.t_s, path.stat().st_size
        while s.loop.t_s - t0 < CONTROL_S:
            execute(s, "target random")
            execute(s, f"wait settled {arm} 3")
        assert rec.sync()
        sim_s, written = s.loop.t_s - t0, path.stat().st_size - bytes0
    mb_per_min = written / sim_s * 60 / 1e6
    print(f"{mb_per_min:.2f} MB per simulated minute ({written} bytes in {sim_s:.1f} s)")
    assert 1.0 < mb_per_min <= MB_PER_MIN
    assert read_properties(path)["dwd"]["record_every_ticks"] == round(500 / DEFAULT_RECORD_HZ)
