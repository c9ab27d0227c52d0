"""Short versions of the reference commands, pinned to the bytes the code wrote before the
restructuring into layers: a change that should not change results must keep them.

The digests were recorded with the code as it stood before the restructuring (and are
the same under the AVX2 and SSE4.2 instruction sets of MKL and of torch's kernels). A
change that means to change results updates them and says why.

The learners' digests hold for the torch that ``constraints.txt`` pins, the one they were
recorded with: another version may round its kernels otherwise, so under it those tests
skip and say why. The scripted baseline's digest does not depend on torch and is checked
everywhere.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import pytest
import torch
from packaging.version import Version

from baselines import cli

CONSTRAINTS = Path(__file__).resolve().parents[1] / "constraints.txt"


def pinned_torch() -> str:
    """The torch version ``constraints.txt`` pins (``torch==X``)."""
    for line in CONSTRAINTS.read_text().splitlines():
        name, pin, version = line.partition("#")[0].partition("==")
        if pin and name.strip().lower() == "torch":
            return version.strip()
    raise AssertionError(f"{CONSTRAINTS.name} pins no torch version (torch==X)")


PINNED_TORCH = pinned_torch()
# "2.13.0+cpu" is the pinned 2.13.0, as pip's constraint reads it (a local tag is ignored)
recorded_with_this_torch = pytest.mark.skipif(
    Version(Version(torch.__version__).public) != Version(PINNED_TORCH),
    reason=f"the learners' digests were recorded with torch {PINNED_TORCH} "
           f"({CONSTRAINTS.name}); torch {torch.__version__} may round otherwise")

TRAIN = ["--grid-size", "10", "--demos", "5", "--episodes", "30", "--seeds", "2",
         "--workers", "1", "--no-progress"]
PINNED_TRAIN = {
    "dueling-sarsa": "b480b83d8d7a7cb6f1779071a0aae0d8c5a9ca19f00beb8582800e86b96728c2",
    "q": "38b5dd1859f56cb2eb04d8defbef5a62dee17e0088fd07608f900c463cd42fcb",
}
PINNED_BASELINE = "a4921ca499815f197326ecff783bcbeb75de386fccc9171c849ed8a740286817"


def sha256(path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


@recorded_with_this_torch
@pytest.mark.parametrize("algo", sorted(PINNED_TRAIN))
def test_train_writes_the_pinned_episodes(algo, tmp_path, capsys):
    out = tmp_path / algo
    assert cli.main(["train", "--algo", algo, *TRAIN, "--out", str(out)]) == 0
    assert sha256(out / "episodes.csv") == PINNED_TRAIN[algo]


def test_baseline_writes_the_pinned_episodes(tmp_path, capsys):
    out = tmp_path / "baseline.csv"
    assert cli.main(["baseline", "--grid-size", "14", "--episodes", "200", "--seed", "3",
                     "--no-progress", "--out", str(out)]) == 0
    assert sha256(out) == PINNED_BASELINE
