"""`dwd bench tracking --ray ADDRESS`: the same jobs on a Ray cluster, for sweeps that outgrow
one machine.

A sweep (robots × rates × arms, with and without identification) is a list of
independent jobs, each a plain dict and a whole simulated session; Ray only
places them. `local` starts a Ray instance on this machine (every core; the
tests use it), `auto` joins the one `ray start` runs here, and `ray://HOST:PORT`
a remote cluster: the project folder (the code and `generated/`, without
`.venv`, `.git` and `logs/`) is shipped as the jobs' working directory, so the
cluster's nodes need the same Python, the lock's packages and this platform
(the generated modules are compiled C). The remote case is not tested here:
this machine has no cluster.

Ray is an optional extra (`make venv-ray`, `requirements-ray.lock`): nothing
else imports it.
"""

from __future__ import annotations

import os
import sys
import traceback
import warnings
from collections.abc import Callable
from pathlib import Path

from runtime.core.errors import ConfigError

ROOT = Path(__file__).resolve().parent.parent
SHIPPED_EXCLUDES = [".venv", ".venv-*", ".git", "logs", "*.rrd", "__pycache__"]


def _ray():
    try:
        import ray
    except ImportError:
        raise ConfigError("--ray needs Ray, an optional extra: `make venv-ray` installs it "
                          "from requirements-ray.lock (or run without --ray: --jobs N "
                          "processes here)") from None
    return ray


def run_on_ray(jobs: list[dict], address: str, work: Callable[[dict], dict],
               report: Callable[[dict, int, int], dict]) -> list[dict]:
    """Every job as a Ray task (one CPU each); `report(run, k, n)` as each one finishes."""
    ray = _ray()
    remote = address.startswith("ray://")
    if not remote:  # the workers start elsewhere: paths from here must not be relative
        jobs = [{**j, "generated": str(Path(j["generated"]).resolve())} for j in jobs]
    try:
        with warnings.catch_warnings():  # a failed connection says so below, in one line
            warnings.simplefilter("ignore")
            ray.init(address=None if address == "local" else address,
                     num_cpus=os.cpu_count() if address == "local" else None,
                     include_dashboard=False, log_to_driver=False, logging_level="ERROR",
                     runtime_env={"working_dir": str(ROOT), "excludes": SHIPPED_EXCLUDES}
                     if remote else None)
    except (ConnectionError, ValueError, RuntimeError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ConfigError(f"--ray {address}: cannot connect ({first}); `local` starts one "
                          "here") from None
    try:
        task = ray.remote(num_cpus=1, max_retries=0)(work)
        pending = {task.remote(job): k for k, job in enumerate(jobs)}
        print(f"dwd bench tracking: {len(jobs)} job(s) on Ray at {address} "
              f"({int(ray.cluster_resources().get('CPU', 0))} CPUs)", file=sys.stderr,
              flush=True)
        done: dict[int, dict] = {}
        waiting = list(pending)
        while waiting:
            ready, waiting = ray.wait(waiting, num_returns=1)
            for ref in ready:
                k = pending[ref]
                try:
                    run = ray.get(ref)
                except Exception as exc:  # a task that died: its row says so
                    traceback.print_exception(exc, file=sys.stderr)
                    run = {"module": jobs[k]["arm"], "rate_hz": jobs[k]["rate"],
                           "failed": f"the job's Ray task failed: {type(exc).__name__}: {exc}"}
                done[k] = report(run, len(done), len(jobs))
        return [done[k] for k in range(len(jobs))]
    finally:
        ray.shutdown()
