"""Shared helpers: the irlab executable the package is compared with, and frame comparison."""

import os
import subprocess
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="session")
def irlab_bin():
    """The `irlab` executable of this repository (IRLAB_BIN, else target/release/irlab)."""
    path = Path(os.environ.get("IRLAB_BIN", ROOT / "target" / "release" / "irlab"))
    if not path.exists():
        pytest.fail(f"{path} does not exist: build it with `cargo build --release` (or set IRLAB_BIN)")
    return str(path)


def cli(irlab_bin, *args, check=True):
    """Runs the executable; returns the completed process (stderr as text)."""
    done = subprocess.run([irlab_bin, *args], capture_output=True, text=True, timeout=600)
    if check and done.returncode != 0:
        raise AssertionError(f"irlab {' '.join(args)} failed ({done.returncode}): {done.stderr}")
    return done


def read(path):
    """A CSV file irlab wrote, read by pandas itself (exact floats)."""
    return pd.read_csv(path, keep_default_na=False, na_values=[""])


def assert_same_frame(ours, theirs):
    """Same columns in the same order, and every cell equal (NaN equal to NaN)."""
    assert list(ours.columns) == list(theirs.columns)
    assert len(ours) == len(theirs)
    for column in ours.columns:
        a, b = ours[column].to_numpy(), theirs[column].to_numpy()
        if a.dtype.kind in "fiu" and b.dtype.kind in "fiu":
            assert np.array_equal(a.astype(float), b.astype(float), equal_nan=True), column
            assert a.dtype.kind == b.dtype.kind or {a.dtype.kind, b.dtype.kind} <= {"i", "u"}, column
        else:
            norm = lambda v: None if (v is None or (isinstance(v, float) and np.isnan(v))) else str(v)
            assert [norm(v) for v in a] == [norm(v) for v in b], column
