"""Fixtures: a fresh coordinator per test module, and small campaign configs."""

from __future__ import annotations

from pathlib import Path
from typing import Iterator

import pytest

import flapfarm
from farm import REPO, Coordinator


def zdt1_config(name: str, population: int = 12, generations: int = 6, seed: int = 1) -> str:
    """A small ZDT1 campaign (the built-in test problem)."""
    return f"""
name = "{name}"
seed = {seed}

[problem]
type = "test"
name = "zdt1"

[nsga]
population_size = {population}
generations = {generations}
"""


@pytest.fixture(scope="module")
def coordinator(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Coordinator]:
    """A coordinator with its own SQLite store, for every test of a module."""
    with Coordinator(tmp_path_factory.mktemp("store") / "flapfarm.db") as c:
        yield c


@pytest.fixture()
def client(coordinator: Coordinator) -> Iterator[flapfarm.Client]:
    with flapfarm.Client(coordinator.url, timeout_s=30) as c:
        yield c


@pytest.fixture()
def repo() -> Path:
    return REPO
