"""irlab from Python: interactive reinforcement-learning experiments as DataFrames, and the
table-cleaning task as a Gymnasium environment.

``irlab.run`` runs one experiment in this process with the same engines, parameter checks and
results as ``irlab run``; ``irlab.sweep`` runs a sweep through the sweep server (a coordinator
and worker processes over shared memory), as ``irlab sweep``. ``irlab.gym`` holds the
environments (registered with Gymnasium as ``irlab/TableCleaning-v0`` when it is installed).
"""

import importlib.util
import os
import signal
import subprocess
import sys
import tempfile
import threading

from . import _native

__version__ = _native.VERSION
__all__ = ["run", "sweep", "Result", "SweepResult", "Question"]

Question = _native.Question


def _arrays(columns):
    """Typed columns from the library as a dict of numpy arrays, in the library's order."""
    import numpy as np

    data = {}
    for name, kind, values in columns:
        if kind == "int":
            data[name] = np.frombuffer(values, dtype=np.int64)
        elif kind == "float":
            data[name] = np.frombuffer(values, dtype=np.float64)
        else:
            data[name] = np.array(values, dtype=object)
    return data


def _frame(columns):
    """Typed columns from the library as a pandas DataFrame, or a dict of numpy arrays without
    pandas. Column names and their order are the library's."""
    data = _arrays(columns)
    try:
        import pandas as pd
    except ImportError:
        return data
    return pd.DataFrame(data)


class Result:
    """What ``irlab.run`` returns.

    ``episodes``: one row per episode with the columns of ``episodes.csv``; ``runs``: every
    episode of every run with the columns of ``runs.csv`` (with ``per_run=True``, else None);
    ``config``: the resolved parameters; ``summary``: the experiment in a few numbers, the row of
    ``summary.csv`` (``auc_reward``, ``auc_reward_ci95``, ``episode_to_threshold``, advice and
    attention per run, ...) with env-steps, wall time and, for ``irl``, the advice totals of
    ``run.toml``'s ``[advice]`` table (key ``advice``); ``evals``: the rows of ``evals.csv``
    when the experiment has evaluation episodes (``eval_every``), else None.
    """

    def __init__(self, raw):
        self.episodes = _frame(raw["episodes"])
        self.runs = _frame(raw["runs"]) if "runs" in raw else None
        self.config = raw["config"]
        metrics = {k: (v[0].item() if v[0] is not None and hasattr(v[0], "item") else v[0])
                   for k, v in _arrays(raw["metrics"]).items()}
        self.summary = {**metrics, **raw["summary"]}
        self.evals = _frame(raw["evals"]) if "evals" in raw else None

    def __repr__(self):
        c = self.config
        return f"<irlab.Result {c['method']}: {c['runs']} runs x {c['episodes']} episodes, seed {c['seed']}>"


def run(
    method,
    runs=None,
    episodes=None,
    seed=None,
    *,
    threads=None,
    batch=None,
    per_run=False,
    advisor=None,
    out=None,
    force=False,
    wait_for_advisor=False,
    **params,
):
    """Runs one experiment, as ``irlab run`` does, and returns a ``Result``.

    Every parameter of ``irlab run`` is a keyword with the name a sweep file gives it
    (``max_steps``, ``advice_timeout_ms``, ...); values are checked by the library, and a bad
    one raises ``ValueError`` with its message. ``runs`` defaults to 100, ``episodes`` to 1000,
    ``seed`` to 1. ``advisor`` is ``"builtin"``, ``"external"`` (advisors attached to ``out``)
    or a callable ``advisor(question) -> action or None`` (``irl`` only), asked through the
    same engine as external advisors. ``out`` (optional) gets ``episodes.csv`` (and
    ``runs.csv``). The GIL is released while the engines step; Ctrl-C stops the experiment
    (the runs in progress finish) and raises KeyboardInterrupt.
    """
    pairs = [("method", method)]
    if episodes is not None:
        pairs.append(("episodes", episodes))
    callable_advisor = None
    if callable(advisor):
        callable_advisor = advisor
        pairs.append(("advisor", "external"))
    elif advisor is not None:
        pairs.append(("advisor", advisor))
    pairs.extend((k, v) for k, v in params.items() if v is not None)
    raw = _native.run(
        pairs,
        runs=runs,
        seed=seed,
        threads=threads,
        batch=batch,
        per_run=per_run,
        advisor=callable_advisor,
        out=None if out is None else os.fspath(out),
        force=force,
        wait_for_advisor=wait_for_advisor,
    )
    return Result(raw)


class SweepResult:
    """What ``irlab.sweep`` returns: ``episodes`` (the sweep's ``episodes.csv``: a ``point``
    column, then the columns of ``irlab run``'s), ``points`` (``points.csv``: each point's
    parameters), ``summary`` (``summary.csv``: a row per point), ``evals`` (``evals.csv``, when
    a point has evaluation episodes, else None) and ``out``, the directory with every output of
    the sweep."""

    def __init__(self, out):
        self.out = os.fspath(out)
        self.episodes = _frame(_native.read_csv(os.path.join(self.out, "episodes.csv")))
        self.points = _frame(_native.read_csv(os.path.join(self.out, "points.csv")))
        self.summary = _frame(_native.read_csv(os.path.join(self.out, "summary.csv")))
        evals = os.path.join(self.out, "evals.csv")
        self.evals = _frame(_native.read_csv(evals)) if os.path.exists(evals) else None

    def __repr__(self):
        return f"<irlab.SweepResult in {self.out}>"


def sweep(
    plan,
    workers=None,
    out=None,
    *,
    resume=False,
    force=False,
    job_runs=None,
    batch=None,
    wait_for_advisor=False,
    stall_timeout_s=None,
):
    """Runs a sweep through the sweep server, as ``irlab sweep`` does, and returns a
    ``SweepResult``.

    ``plan`` is a sweep file or a dict of the same shape (``{"name": ..., "runs": ...,
    "params": {...}, "grid": {...}, "points": [...]}``; its file paths are relative to the
    current directory). The coordinator and its ``workers`` (default: the number of cores) are
    processes of their own, talking over shared memory; ``out`` (default: a new temporary
    directory) gets every output file. A mistake in the plan raises ``ValueError`` before any
    work. Ctrl-C stops the sweep, keeping its finished jobs: ``resume=True`` finishes it.
    """
    plan_dir = None
    try:
        if isinstance(plan, dict):
            text = _native.plan_toml(plan, os.getcwd())
            plan_dir = tempfile.TemporaryDirectory(prefix="irlab-plan-")
            file = os.path.join(plan_dir.name, "plan.toml")
            with open(file, "w", encoding="utf-8") as f:
                f.write(text)
        else:
            file = os.fspath(plan)
        if out is None:
            out = tempfile.mkdtemp(prefix="irlab-sweep-")
        out = os.fspath(out)
        argv = ["sweep", file, "--out", out]
        for flag, value in [
            ("--workers", workers),
            ("--job-runs", job_runs),
            ("--batch", batch),
            ("--stall-timeout-s", stall_timeout_s),
        ]:
            if value is not None:
                argv += [flag, str(value)]
        for flag, on in [
            ("--resume", resume),
            ("--force", force),
            ("--wait-for-advisor", wait_for_advisor),
        ]:
            if on:
                argv.append(flag)
        _run_front_end(argv, out)
    finally:
        if plan_dir is not None:
            plan_dir.cleanup()
    return SweepResult(out)


def _run_front_end(argv, out):
    """Runs ``python -m irlab._cli ARGV`` and waits for it, passing its messages on to
    ``sys.stderr``. Exit code 2 (bad input) raises ValueError with its message, 130 and Ctrl-C
    here KeyboardInterrupt (after the process has stopped cleanly), others RuntimeError."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "irlab._cli", *argv],
        stdin=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    lines = []

    def relay():
        for line in proc.stderr:
            lines.append(line.rstrip("\n"))
            sys.stderr.write(line)

    reader = threading.Thread(target=relay, daemon=True)
    reader.start()
    interrupted = False
    while True:
        try:
            proc.wait(timeout=0.1)
            break
        except subprocess.TimeoutExpired:
            continue
        except KeyboardInterrupt:
            # The coordinator stops its workers and keeps the journal; wait for it to finish.
            interrupted = True
            proc.send_signal(signal.SIGINT)
    reader.join()
    errors = [l[len("irlab: ") :] for l in lines if l.startswith("irlab: ")]
    message = errors[-1] if errors else "\n".join(lines[-5:])
    if interrupted or proc.returncode == 130:
        raise KeyboardInterrupt(
            f"sweep interrupted; its finished jobs are kept in {out} (resume=True finishes it)"
        )
    if proc.returncode == 2:
        raise ValueError(message)
    if proc.returncode != 0:
        raise RuntimeError(f"the sweep failed (exit code {proc.returncode}): {message}")


if importlib.util.find_spec("gymnasium") is not None:
    from . import gym  # registers irlab/TableCleaning-v0
