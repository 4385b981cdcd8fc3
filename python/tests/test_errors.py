"""Bad keywords and values: ValueError with the library's message, before any work."""

import pytest

import irlab
from conftest import cli


@pytest.mark.parametrize(
    "kwargs,message",
    [
        ({"alpah": 0.3}, "unknown parameter alpah; did you mean alpha?"),
        ({"alpha": 1.5}, "alpha = 1.5: the learning rate α must be in (0, 1]"),
        ({"gamma": -0.1}, "gamma = -0.1: the discount factor γ must be in [0, 1]"),
        ({"episodes": 0}, "episodes = 0: must be between 1 and 4294967295"),
        ({"alpha": "fast"}, 'alpha = "fast": expected a number'),
        ({"max_steps": 2.5}, "max_steps = 2.5: expected an integer"),
        ({"feedback": 0.5}, "feedback = 0.5: applies only to method irl (this experiment is aff)"),
        ({"affordances": "no-such-model.bin"}, "no-such-model.bin"),
    ],
)
def test_bad_values_raise_value_error_with_the_library_message(kwargs, message):
    with pytest.raises(ValueError) as raised:
        irlab.run("aff", **{"runs": 2, "episodes": 2, **kwargs})
    assert message in str(raised.value)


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
    with pytest.raises(ValueError, match="method = \"sarsa\": allowed: rl, aff, irl"):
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
