"""Fixtures shared by several test modules."""

from __future__ import annotations

import compileall
from pathlib import Path

# Byte-compile the package before anything imports it. With PYTHONDONTWRITEBYTECODE set (as on
# this project's machines) Python writes no .pyc of its own, so every `riskdsl` process the
# tests start (the documents' commands, the CLI tests: dozens) and every xdist worker compiled the
# package's sources again: 0.83 s for `python -m riskdsl check FILE` against 0.72 s with them
# compiled. The files go to the git-ignored __pycache__ folders; a source edited later is
# simply compiled again in memory (its .pyc no longer matches its timestamp). When they are up to
# date, this costs ~0.1 s.
compileall.compile_dir(Path(__file__).resolve().parent.parent / "riskdsl", quiet=2)

import numpy as np  # noqa: E402
import pytest  # noqa: E402
from known_scenes import Q0, QF  # noqa: E402

from riskdsl.plan.collision import CollisionChecker  # noqa: E402
from riskdsl.robot.kinematics import forward_kinematics  # noqa: E402
from riskdsl.robot.panda import Panda, load_panda  # noqa: E402


@pytest.fixture(scope="module")
def panda() -> Panda:
    return load_panda()


@pytest.fixture(scope="module")
def empty(panda: Panda) -> CollisionChecker:
    """The paper's task with no obstacle."""
    return CollisionChecker(np.zeros((0, 3)), np.zeros(0), robot=panda)


@pytest.fixture(scope="module")
def blocked(panda: Panda) -> CollisionChecker:
    """A sphere of 0.1 m on the EE position at the middle of the straight joint-space line."""
    mid = forward_kinematics(panda.chain, 0.5 * (Q0 + QF)).ee_position
    return CollisionChecker(mid[None, :], np.array([0.1]), robot=panda)
