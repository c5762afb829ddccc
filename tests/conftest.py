"""Shared fixtures: towns are built once per test session, in a temporary folder."""

from __future__ import annotations

from pathlib import Path

import pytest

from simdata.town.build import build_towns, plan_towns


@pytest.fixture(scope="session")
def towns_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The five styles, town01..town05, built with seed 0."""
    out = tmp_path_factory.mktemp("towns")
    build_towns(plan_towns(5, seed=0), out, workers=2)
    return out
