"""Ctrl-C returns control: SIGINT to the interpreter (as a notebook's interrupt sends it) stops
an experiment or a sweep with KeyboardInterrupt, and the interpreter's handlers survive."""

import os
import signal
import subprocess
import sys
import textwrap
import time

import pytest

SCRIPT = textwrap.dedent(
    """
    import sys, time, irlab
    what, out = sys.argv[1], sys.argv[2]
    if what == "after-shared-memory":
        # Shared memory in this process (an external-advice run that finds no advisor) must
        # leave Python's Ctrl-C working.
        try:
            irlab.run("irl", advisor="external", out=out + "/ext")
        except ValueError as e:
            assert "no external advisor" in str(e), e
    for attempt in range(2):
        print("ready", flush=True)
        start = time.monotonic()
        try:
            if what == "sweep":
                irlab.sweep({"name": "long", "runs": 100000, "episodes": 1000,
                             "params": {"method": "rl"}}, workers=2, out=out + "/sweep")
            elif what == "advisor":
                irlab.run("irl", runs=100000, episodes=1000, advisor=lambda q: None)
            else:
                irlab.run("rl", runs=100000, episodes=1000)
        except KeyboardInterrupt as e:
            print("interrupted after %.1f s: %s" % (time.monotonic() - start, e), flush=True)
        if what == "sweep":
            break
    """
)


def interrupt(tmp_path, what):
    proc = subprocess.Popen([sys.executable, "-c", SCRIPT, what, str(tmp_path)],
                            stdout=subprocess.PIPE, text=True)
    lines = []
    try:
        for _ in range(1 if what == "sweep" else 2):
            assert proc.stdout.readline().strip() == "ready"
            time.sleep(1.0)
            os.kill(proc.pid, signal.SIGINT)  # the interpreter only, as a notebook does
            line = proc.stdout.readline()
            lines.append(line)
            assert line.startswith("interrupted"), line
        assert proc.wait(timeout=120) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
    return lines


@pytest.mark.parametrize("what", ["run", "advisor", "after-shared-memory"])
def test_ctrl_c_stops_an_experiment_and_can_be_pressed_again(tmp_path, what):
    interrupt(tmp_path, what)


def processes_naming(text):
    found = []
    for pid in os.listdir("/proc"):
        if pid.isdigit():
            try:
                with open(f"/proc/{pid}/cmdline", "rb") as f:
                    if text.encode() in f.read():
                        found.append(int(pid))
            except OSError:
                pass
    return found


def test_ctrl_c_stops_a_sweep_its_processes_and_keeps_its_journal(tmp_path):
    lines = interrupt(tmp_path, "sweep")
    assert "resume=True" in lines[0]
    out = tmp_path / "sweep"
    assert (out / "journal.bin").exists()
    # The coordinator and its workers are gone (they name the output directory).
    assert processes_naming(str(out)) == []
