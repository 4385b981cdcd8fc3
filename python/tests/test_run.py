"""irlab.run and irlab.sweep give the numbers of the irlab executable, cell by cell."""

import numpy as np
import pytest

import irlab
from conftest import assert_same_frame, cli, read

# Every method, and for irl the parameters that shape advice.
CASES = [
    ("rl", {}),
    ("aff", {"affordances": "oracle"}),
    ("aff", {}),
    ("irl", {"feedback": 0.3, "consistency": 0.8}),
    ("irl", {"feedback": 0.6, "decay": 0.9, "alpha": 0.2, "epsilon": 0.2}),
    # The readings of the paper and their parameters.
    ("rl", {"reading": "authors"}),
    ("aff", {"q_init_max": 0.05, "failure_q": -0.2, "update": "q-learning", "affordances": "oracle"}),
    ("irl", {"reading": "authors", "feedback": 0.2}),
    # Teaching strategies, exploration rules, Advise and evaluation episodes.
    ("irl", {"advice": "mistake", "budget": 50, "threshold": 0.02}),
    ("irl", {"advice": "ask-uncertain", "ask_threshold": 0.3, "follow": 0.5}),
    ("irl", {"advice": "advise", "feedback": 0.4, "exploration": "softmax", "tau": 0.2}),
    ("rl", {"exploration": "vdbe", "sigma": 0.5}),
    ("aff", {"exploration": "vdbe-softmax", "eval_every": 20, "eval_episodes": 2}),
]


def flags(params):
    out = []
    for key, value in params.items():
        out += [f"--{key.replace('_', '-')}", str(value)]
    return out


@pytest.mark.parametrize("method,params", CASES)
def test_run_equals_the_cli(tmp_path, irlab_bin, method, params):
    runs, episodes, seed = 40, 60, 7
    out = tmp_path / "cli"
    cli(irlab_bin, "run", "--method", method, "--runs", str(runs), "--episodes", str(episodes),
        "--seed", str(seed), "--per-run", "--out", str(out), *flags(params))
    result = irlab.run(method, runs=runs, episodes=episodes, seed=seed, per_run=True, threads=2,
                       batch=16, **params)
    assert_same_frame(result.episodes, read(out / "episodes.csv"))
    assert_same_frame(result.runs, read(out / "runs.csv"))
    assert result.config["method"] == method and result.config["runs"] == runs
    assert result.summary["env_steps"] == int(result.episodes["mean_steps"].sum() * runs + 0.5)
    # The summary metrics are summary.csv's, and evals evals.csv's.
    summary = read(out / "summary.csv")
    for column in summary.columns:
        got, want = result.summary[column], summary[column][0]
        assert (got == want) or (got != got and want != want), column
    if "eval_every" in params:
        assert_same_frame(result.evals, read(out / "evals.csv"))
    else:
        assert result.evals is None and not (out / "evals.csv").exists()


def test_out_gets_the_files_the_cli_writes(tmp_path, irlab_bin):
    cli(irlab_bin, "run", "--method", "aff", "--runs", "12", "--episodes", "30",
        "--out", str(tmp_path / "cli"))
    irlab.run("aff", runs=12, episodes=30, out=tmp_path / "py")
    assert (tmp_path / "py" / "episodes.csv").read_bytes() == (tmp_path / "cli" / "episodes.csv").read_bytes()
    with pytest.raises(ValueError, match="already holds results"):
        irlab.run("aff", runs=12, episodes=30, out=tmp_path / "py")


def test_without_pandas_columns_are_numpy_arrays(monkeypatch):
    import builtins

    real_import = builtins.__import__

    def no_pandas(name, *args, **kwargs):
        if name == "pandas":
            raise ImportError("no pandas here")
        return real_import(name, *args, **kwargs)

    with_pandas = irlab.run("rl", runs=5, episodes=10)
    monkeypatch.setattr(builtins, "__import__", no_pandas)
    result = irlab.run("rl", runs=5, episodes=10)
    assert isinstance(result.episodes, dict)
    assert list(result.episodes) == list(with_pandas.episodes.columns)
    assert result.episodes["runs"].dtype == np.int64
    assert np.array_equal(result.episodes["mean_steps"], with_pandas.episodes["mean_steps"])


SWEEP = {
    "name": "python",
    "runs": 24,
    "episodes": 30,
    "seed": 3,
    "job_runs": 5,
    "params": {"method": "irl", "feedback": 0.4},
    "grid": {"consistency": [0.5, 1.0]},
    "points": [{"method": "aff"}, {"method": "rl"}, {"method": "aff", "affordances": "oracle"}],
}


def sweep_file(path):
    text = """name = "python"
runs = 24
episodes = 30
seed = 3
job_runs = 5
[params]
method = "irl"
feedback = 0.4
[grid]
consistency = [0.5, 1.0]
[[points]]
method = "aff"
[[points]]
method = "rl"
[[points]]
method = "aff"
affordances = "oracle"
"""
    path.write_text(text)
    return path


def test_sweep_equals_the_cli_sweep_and_each_point_equals_run(tmp_path, irlab_bin):
    file = sweep_file(tmp_path / "plan.toml")
    cli(irlab_bin, "sweep", str(file), "--out", str(tmp_path / "cli"), "--workers", "2")
    from_dict = irlab.sweep(SWEEP, workers=2, out=tmp_path / "dict")
    from_file = irlab.sweep(file, workers=1, out=tmp_path / "file")
    expected = read(tmp_path / "cli" / "episodes.csv")
    assert list(expected.columns)[0] == "point"
    for result in (from_dict, from_file):
        assert_same_frame(result.episodes, expected)
        assert_same_frame(result.points, read(tmp_path / "cli" / "points.csv"))
        assert_same_frame(result.summary, read(tmp_path / "cli" / "summary.csv"))
        assert result.evals is None
    # Each point's rows are irlab.run's with its parameters.
    points = from_dict.points
    for point in range(len(points)):
        row = points.iloc[point]
        params = {k: row[k] for k in ("feedback", "consistency") if row["method"] == "irl"}
        if isinstance(row["affordances"], str) and row["affordances"] == "oracle":
            params["affordances"] = "oracle"
        single = irlab.run(row["method"], runs=24, episodes=30, seed=3, **params)
        rows = from_dict.episodes[from_dict.episodes["point"] == point].drop(columns="point")
        assert_same_frame(single.episodes, rows.reset_index(drop=True))


def test_a_bad_plan_is_refused_before_any_work(tmp_path):
    bad = dict(SWEEP, params={"method": "irl", "feedbak": 0.4})
    with pytest.raises(ValueError, match="did you mean feedback"):
        irlab.sweep(bad, out=tmp_path / "bad")
    assert not (tmp_path / "bad").exists()
    file = tmp_path / "bad.toml"
    file.write_text('name = "x"\n[params]\nalpha = 3\n')
    with pytest.raises(ValueError, match=r"bad.toml:3:9: point 0: alpha = 3: the learning rate"):
        irlab.sweep(file, out=tmp_path / "bad2")


def test_relative_paths_of_a_dict_plan_are_relative_to_the_current_directory(tmp_path, irlab_bin, monkeypatch):
    cli(irlab_bin, "train-trainer", "--out", str(tmp_path / "trainer.bin"))
    monkeypatch.chdir(tmp_path)
    plan = {"name": "t", "runs": 6, "episodes": 10, "params": {"method": "irl", "trainer": "trainer.bin"}}
    result = irlab.sweep(plan, workers=1, out=tmp_path / "out")
    assert result.points["trainer"][0] == str(tmp_path / "trainer.bin")
    direct = irlab.run("irl", runs=6, episodes=10, trainer="trainer.bin")
    assert_same_frame(direct.episodes, result.episodes.drop(columns="point"))
