"""A Python callable as the advisor: the external-advice engine's counts, timeouts and refusals."""

import subprocess
import sys
import time
import traceback

import numpy as np
import pytest

import irlab
from conftest import assert_same_frame, cli, read


@pytest.fixture(scope="module")
def trainer(tmp_path_factory, irlab_bin):
    d = tmp_path_factory.mktemp("trainer")
    cli(irlab_bin, "train-trainer", "--out", str(d / "trainer.bin"))
    table = cli(irlab_bin, "trainer-table", "--trainer", str(d / "trainer.bin")).stdout
    q = np.loadtxt(table.splitlines()[1:], delimiter=",", dtype=np.float32)[:, 1:]
    return d / "trainer.bin", q


def test_a_callable_like_the_trainer_gives_the_builtin_advisor_s_results(tmp_path, trainer, irlab_bin):
    path, q = trainer
    seen = []

    def best(question):
        seen.append(question)
        # The afforded action with the highest value, ties to the lowest code (C = 1).
        return max(question.afforded, key=lambda a: (q[question.state][a], -a))

    result = irlab.run("irl", runs=20, episodes=30, seed=9, feedback=0.4, advisor=best)
    cli(irlab_bin, "run", "--method", "irl", "--runs", "20", "--episodes", "30", "--seed", "9",
        "--feedback", "0.4", "--trainer", str(path), "--consistency", "1", "--out", str(tmp_path / "b"))
    assert_same_frame(result.episodes, read(tmp_path / "b" / "episodes.csv"))
    advice = result.summary["advice"]
    assert advice["asked"] == advice["answered"] == len(seen) > 0
    assert advice["timed_out"] == advice["rejected"] == 0
    assert result.episodes["advice_asked"].sum() == len(seen)
    q0 = seen[0]
    assert q0.proposed in range(8) and q0.state in range(45)
    assert isinstance(q0.afforded, list) and set(q0.afforded) <= set(range(8)) and q0.afforded
    assert isinstance(q0.description, str)


def test_no_advice_and_refused_answers_are_counted():
    none = irlab.run("irl", runs=8, episodes=10, advisor=lambda q: None, affordances="oracle")
    # "No advice" is an answer: asked and answered, no action advised.
    a = none.summary["advice"]
    assert a["asked"] == a["answered"] > 0 and none.episodes["advice_rate"].max() == 0.0

    def not_afforded(question):
        return next(a for a in range(8) if a not in question.afforded)

    refused = irlab.run("irl", runs=4, episodes=3, advisor=not_afforded, advice_timeout_ms=5,
                        affordances="oracle")
    r = refused.summary["advice"]
    # Rejected, never executed; the question then times out (a question whose deadline passes
    # before its answer arrives times out without a rejection).
    assert r["asked"] == r["timed_out"] >= r["rejected"] > 0 and r["answered"] == 0
    assert refused.episodes["advice_rate"].max() == 0.0


def test_a_slow_advisor_times_out_and_its_late_answers_are_counted():
    def slow(question):
        time.sleep(0.03)
        return question.afforded[0]

    result = irlab.run("irl", runs=2, episodes=2, max_steps=30, advisor=slow, advice_timeout_ms=5,
                       affordances="oracle", threads=1)
    a = result.summary["advice"]
    assert a["timed_out"] == a["asked"] > 0 and a["answered"] == 0
    assert a["late_or_duplicate"] > 0


def test_an_advisor_that_raises_stops_the_run_with_its_traceback():
    calls = []

    def broken(question):
        calls.append(question)
        if len(calls) == 50:
            raise ZeroDivisionError("the advisor broke")
        return None

    with pytest.raises(ZeroDivisionError, match="the advisor broke") as raised:
        irlab.run("irl", runs=200, episodes=1000, advisor=broken)
    frames = [f.name for f in traceback.extract_tb(raised.value.__traceback__)]
    assert "broken" in frames
    assert len(calls) == 50


def test_a_callable_that_returns_nonsense_is_a_type_error():
    with pytest.raises(TypeError, match="must return an action code"):
        irlab.run("irl", runs=2, episodes=2, advisor=lambda q: "left")


def test_external_advisors_attach_to_out(tmp_path, trainer, irlab_bin):
    path, _ = trainer
    out = tmp_path / "ext"
    advisor = subprocess.Popen([irlab_bin, "advisor", "--trainer", str(path), "--attach", str(out)],
                               stderr=subprocess.PIPE, text=True)
    try:
        advisor.stderr.readline()  # "advisor: ... advising DIR"
        result = irlab.run("irl", runs=10, episodes=10, seed=2, advisor="external", out=out, force=True)
    finally:
        advisor.terminate()
        advisor.wait(timeout=30)
    builtin = irlab.run("irl", runs=10, episodes=10, seed=2, trainer=str(path), consistency=1)
    assert_same_frame(result.episodes, builtin.episodes)
    assert result.summary["advice"]["advisor"] == "external"
