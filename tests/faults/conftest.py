"""The fault harnesses' fixtures: the shim, built with the system's C compiler (no compiler
fails the harnesses, it does not skip them), and each scenario's undisturbed run, made once
for all of pytest-xdist's workers."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from fault_harness import SCENARIOS, NoCompiler, Reference, build_shim, shared_reference


@pytest.fixture(scope="session")
def shim(tmp_path_factory) -> Path:
    try:
        return build_shim(tmp_path_factory.mktemp("shim"))
    except NoCompiler as exc:
        pytest.fail(str(exc), pytrace=False)


def shared_root(tmp_path_factory) -> Path:
    """A directory every pytest-xdist worker of this session sees (their base's parent)."""
    base = tmp_path_factory.getbasetemp()
    return base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base


@pytest.fixture(scope="session")
def references(shim, tmp_path_factory):
    """``references(name)``: the undisturbed run of :data:`SCENARIOS[name]`."""
    made: dict[str, Reference] = {}
    root = shared_root(tmp_path_factory) / "fault-references"

    def get(name: str) -> Reference:
        if name not in made:
            made[name] = shared_reference(shim, SCENARIOS[name], root / name)
        return made[name]

    return get
