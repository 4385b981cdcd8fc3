"""Bad keywords and values: ValueError with the library's message, before any work."""

import pytest

import irlab
from conftest import cli


def sweep_message(irlab_bin, tmp_path, kwargs):
    """What `irlab sweep` says of the same keys in a point of a sweep file, without the
    location (file:line:column, point 0)."""
    import json

    lines = ['name = "x"', "runs = 2", "episodes = 2", "[[points]]", 'method = "aff"']
    lines += [f"{k} = {json.dumps(v)}" for k, v in kwargs.items()]
    plan = tmp_path / "p.toml"
    plan.write_text("\n".join(lines) + "\n")
    done = cli(irlab_bin, "sweep", str(plan), "--out", str(tmp_path / "o"), check=False)
    assert done.returncode == 2, done.stderr
    message = done.stderr.strip().splitlines()[-1]
    message = message.removeprefix("irlab: ").split(": ", 1)[1]  # file:line:column
    return message.removeprefix("point 0: ")


@pytest.mark.parametrize(
    "kwargs,hint",
    [
        ({"alpah": 0.3}, "did you mean alpha?"),
        ({"alpha": 1.5}, "alpha = 1.5"),
        ({"gamma": -0.1}, "gamma = -0.1"),
        ({"episodes": 0}, "episodes = 0"),
        ({"alpha": "fast"}, "alpha"),
        ({"max_steps": 2.5}, "max_steps = 2.5"),
        ({"feedback": 0.5}, "irl"),
        ({"affordances": "no-such-model.bin"}, "no-such-model.bin"),
    ],
)
def test_bad_values_raise_value_error_with_the_library_message(irlab_bin, tmp_path, kwargs, hint):
    with pytest.raises(ValueError) as raised:
        irlab.run("aff", **{"runs": 2, "episodes": 2, **kwargs})
    assert hint in str(raised.value)
    if "affordances" not in kwargs:  # a missing file is found by the coordinator, with its point
        assert str(raised.value) == sweep_message(irlab_bin, tmp_path, kwargs)


def test_messages_are_the_cli_s(irlab_bin, tmp_path):
    # The same value refused by `irlab run` and by a sweep file says the same thing.
    with pytest.raises(ValueError) as raised:
        irlab.run("irl", consistency=1.5)
    run = cli(irlab_bin, "run", "--method", "irl", "--consistency", "1.5", "--out", str(tmp_path / "o"), check=False)
    assert run.returncode == 2
    allowed = str(raised.value).split(": ", 1)[1]
    assert allowed in run.stderr
    plan = tmp_path / "p.toml"
    plan.write_text('name = "x"\n[params]\nmethod = "irl"\nconsistency = 1.5\n')
    swept = cli(irlab_bin, "sweep", str(plan), "--out", str(tmp_path / "s"), check=False)
    assert swept.returncode == 2
    assert str(raised.value) in swept.stderr


def test_other_mistakes():
    with pytest.raises(ValueError, match="sarsa: allowed: rl, aff, irl"):
        irlab.run("sarsa")
    with pytest.raises(ValueError, match="runs = 0: must be at least 1"):
        irlab.run("rl", runs=0)
    with pytest.raises(ValueError, match="trainer applies only to method irl"):
        irlab.run("aff", trainer="t.bin")
    with pytest.raises(ValueError, match="applies only to method irl"):
        irlab.run("aff", advisor=lambda q: None)
    with pytest.raises(ValueError, match="belongs to the built-in advisor"):
        irlab.run("irl", advisor=lambda q: None, consistency=0.5)
    with pytest.raises(ValueError, match="give out=DIR"):
        irlab.run("irl", advisor="external")
    with pytest.raises(TypeError, match="cannot use a value of type"):
        irlab.run("aff", alpha=object())
