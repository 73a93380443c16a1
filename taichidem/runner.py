"""Many runs on Dask: each job is a function called in a fresh Python process.

A job is `module:function` and its keyword arguments (JSON). Each job runs in its own process
because Taichi has one runtime per process (one precision, one thread count): two runs in one
process would share it, and a crash takes only its own process down. The process runs with
`TAICHIDEM_THREADS=1` (one core per job; the workers are the parallelism), its output goes to the
job's log file, and its return value comes back as JSON.

The jobs are Dask tasks (`dask.distributed`): on a LocalCluster by default, one worker per core
with one thread each (the workers run in this process: each only waits on its job's process), or
on a running cluster (`scheduler="tcp://HOST:8786"`, for example one that dask-jobqueue starts on
SLURM or PBS; its workers must see the same files). Ctrl-C sets a Dask Event that every running
job watches: its process gets SIGINT (a run checkpoints and stops), the job returns
"interrupted", and `run_jobs` raises KeyboardInterrupt once all have come back.
"""
from __future__ import annotations

import contextlib
import importlib
import json
import os
import signal
import subprocess
import sys
import time
import uuid
from pathlib import Path

STOP_GRACE_S = 60.0  # how long an interrupted job's process may take to checkpoint and stop


def call(func: str, kwargs: dict, log: str | os.PathLike, stop=None) -> dict:
    """Call `func` ("module:function") with `kwargs` in a fresh Python process with
    TAICHIDEM_THREADS=1, its stdout and stderr to `log`. Returns {"status": "ok", "result": ...},
    {"status": "failed", "error": one line} or {"status": "interrupted"}. `stop`: something with
    `is_set()` (a Dask Event), polled while the process runs; once set the process gets SIGINT."""
    if stop is not None and _is_set(stop):  # stopped before it started
        return {"status": "interrupted"}
    log = Path(log)
    log.parent.mkdir(parents=True, exist_ok=True)
    result = log.with_name(f".{log.stem}.{uuid.uuid4().hex}.result.json")
    env = {**os.environ, "TAICHIDEM_THREADS": "1", "TAICHIDEM_JOB_RESULT": str(result)}
    with open(log, "a") as fh:  # a rerun's attempt goes after the last one's
        fh.write(f"--- {time.strftime('%Y-%m-%d %H:%M:%S')} {func}\n")
        fh.flush()
        # its own session: a terminal's Ctrl-C reaches the sweep only, which stops each run once
        # (through `stop`), so that a run is never signalled twice (a second signal aborts it at once)
        proc = subprocess.Popen([sys.executable, "-m", "taichidem.runner", func], stdin=subprocess.PIPE,
                                stdout=fh, stderr=subprocess.STDOUT, env=env, text=True, start_new_session=True)
        proc.stdin.write(json.dumps(kwargs))
        proc.stdin.close()
        interrupted = False
        while True:
            try:
                rc = proc.wait(timeout=0.5)
                break
            except subprocess.TimeoutExpired:
                if not interrupted and stop is not None and _is_set(stop):
                    interrupted = True
                    proc.send_signal(signal.SIGINT)
                    try:
                        rc = proc.wait(timeout=STOP_GRACE_S)
                    except subprocess.TimeoutExpired:
                        proc.kill()
                        rc = proc.wait()
                    break
    try:
        if rc == 0 and result.exists():
            return {"status": "ok", "result": json.loads(result.read_text())}
    finally:
        result.unlink(missing_ok=True)
    if interrupted or rc in (130, -signal.SIGINT):
        return {"status": "interrupted"}
    return {"status": "failed", "error": last_error(log, rc)}


def _is_set(event) -> bool:
    try:
        return event.is_set()
    except Exception:  # the scheduler gone: carry on, the job finishes on its own
        return False


def last_error(log: Path, rc: int) -> str:
    """The one-line error a job's process printed last (taichidem's "error: ... fix: ..." line, or
    a traceback's last line), else its exit status."""
    try:
        lines = [ln.strip() for ln in log.read_text(errors="replace").splitlines() if ln.strip()]
    except OSError:
        lines = []
    starts = [k for k, ln in enumerate(lines) if ln.startswith("--- ")]
    lines = lines[starts[-1] + 1:] if starts else lines  # this attempt's output only
    for ln in reversed(lines):
        if ln.startswith("taichidem: error: "):
            return ln[len("taichidem: error: "):]
    tail = lines[-1] if lines else "no output"
    return f"exited with status {rc}: {tail}"


def _dask_job(job: dict, stop_name: str) -> dict:
    """A Dask task: one job (runs on a worker)."""
    from distributed import Event

    return call(job["func"], job["kwargs"], job["log"], stop=Event(stop_name))


def _reachable(address: str):
    """Raise OSError at once when nothing listens at a tcp:// address (Dask itself would retry
    until its timeout)."""
    import socket
    from urllib.parse import urlsplit

    u = urlsplit(address)
    if u.scheme == "tcp" and u.hostname and u.port:
        socket.create_connection((u.hostname, u.port), timeout=10).close()


def check_workers(workers: int | None):
    from .errors import SceneError

    if workers is not None and workers < 1:
        raise SceneError("--workers", str(workers), "must be >= 1", "give the number of workers, e.g. 2")


@contextlib.contextmanager
def client(workers: int | None = None, scheduler: str | None = None):
    """A Dask client: connected to `scheduler`, or to a new LocalCluster of `workers` workers (one
    thread each; default one per core)."""
    import logging

    from distributed import Client, LocalCluster

    from .errors import SceneError

    check_workers(workers)

    logging.getLogger("distributed").setLevel(logging.ERROR)  # its start-up chatter; errors still show
    if scheduler:
        try:
            _reachable(scheduler)
            c = Client(scheduler, timeout="20s")
        except (OSError, TimeoutError) as e:
            raise SceneError("--scheduler", scheduler, f"cannot be reached ({e})",
                             "start it first (dask scheduler; dask worker ADDRESS) or check the address") from None
        with c:
            yield c
        return
    n = workers or len(os.sched_getaffinity(0))
    with LocalCluster(n_workers=n, threads_per_worker=1, processes=False, dashboard_address=None) as cluster, \
            Client(cluster) as c:
        yield c


def run_jobs(jobs: list[dict], on_done, workers: int | None = None, scheduler: str | None = None,
             progress: bool = True, what: str = "runs"):
    """Run `jobs` (dicts with name, func, kwargs, log) on Dask; `on_done(job, outcome)` for each as it
    ends (outcome: `call`'s dict), in the order they end. Ctrl-C: every running job is asked to stop
    (its run checkpoints), then KeyboardInterrupt is raised."""
    from distributed import Event, as_completed
    from tqdm import tqdm

    if not jobs:
        return
    with client(workers, scheduler) as c, _stop_signals():
        stop_name = f"taichidem-stop-{uuid.uuid4().hex}"
        stop = Event(stop_name, client=c)
        futures = {c.submit(_dask_job, j, stop_name, key=f"{j['name']}-{uuid.uuid4().hex}", pure=False): j
                   for j in jobs}
        bar = tqdm(total=len(jobs), unit=what[:-1] if what.endswith("s") else what, desc=what, disable=not progress)
        failed, seen = 0, set()
        try:
            for fut in as_completed(futures):
                seen.add(fut)
                try:
                    outcome = fut.result()
                except Exception as e:  # the task itself lost (a worker killed, a node pre-empted): a failed row
                    outcome = {"status": "failed", "error": f"its Dask task failed ({type(e).__name__}: "
                                                            f"{' '.join(str(e).split())})"}
                failed += outcome["status"] == "failed"
                on_done(futures[fut], outcome)
                bar.update(1)
                if failed:
                    bar.set_postfix_str(f"{failed} failed", refresh=False)
        except KeyboardInterrupt:
            # every job not yet ended sees the event: a running one stops its process (which
            # checkpoints), one not started returns at once; wait for them all, keeping what ended
            stop.set()
            deadline = time.monotonic() + STOP_GRACE_S + 5
            for f in [f for f in futures if f not in seen]:
                with contextlib.suppress(Exception):
                    on_done(futures[f], f.result(timeout=max(0.1, deadline - time.monotonic())))
            raise
        finally:
            bar.close()


@contextlib.contextmanager
def _stop_signals():
    """SIGTERM and SIGHUP (a batch system's or a closed terminal's stop) act as Ctrl-C does."""
    import threading

    def interrupt(signum, frame):
        raise KeyboardInterrupt

    names = [nm for nm in ("SIGTERM", "SIGHUP") if hasattr(signal, nm)]
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = {nm: signal.signal(getattr(signal, nm), interrupt) for nm in names}
    try:
        yield
    finally:
        for nm, h in old.items():
            signal.signal(getattr(signal, nm), h)


def _main():
    """`python -m taichidem.runner module:function`: kwargs JSON on stdin, the JSON result to the
    file named by TAICHIDEM_JOB_RESULT."""
    module, name = sys.argv[1].split(":")
    kwargs = json.loads(sys.stdin.read())
    result = getattr(importlib.import_module(module), name)(**kwargs)
    path = Path(os.environ["TAICHIDEM_JOB_RESULT"])
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(result))
    os.replace(tmp, path)


if __name__ == "__main__":
    _main()
