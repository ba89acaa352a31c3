"""Small real data for the report tests, written in the pipeline's own contract.

The runs are simulated here (``Case.simulate``) and their rows built by the worker's own
:func:`pipeline.execution.execute.result_row`; trajectories are fed to the report through its
injectable ``read_state`` (no MCAP needed).
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import tetherlift as tl
from pipeline.config.schema import Case
from pipeline.execution.execute import RunSpec, result_row
from pipeline.report import build_report

CIRCULAR = tl.TetherSystem(86_000.0, 23_100.0, 500.0, initial_length_m=10.0, max_length_km=100.0)
ELLIPTIC = tl.TetherSystem(1e5, 500.0, 500.0, initial_length_m=10.0, max_length_km=100.0)
ORBIT = tl.InitialOrbit(7516.0)


def _simulated(attitude: tl.InitialAttitude, scheme: tl.DeploymentScheme) -> Case:
    return Case(CIRCULAR, ORBIT, tl.SimulatedRelease(), attitude, scheme, tl.HeyokaOptions())


def _row(study: str, index: int, case: Case, result: tl.RunResult) -> dict:
    spec = RunSpec(f"{study}-{index:04d}", study, case.run_config(), None, 10.0)
    return result_row(spec, result.status, result.status_reason, case, result)


def _simulate_study(study, cases, trajectories=None):
    rows = []
    for i, case in enumerate(cases):
        result = case.simulate(10.0 if trajectories is not None else None)
        row = _row(study, i, case, result)
        if trajectories is not None:
            trajectories[(study, row["run_id"])] = result.trajectory.as_dict()
        rows.append(row)
    return pd.DataFrame(rows)


def make_study_data(data_dir: Path) -> dict:
    """Write small real data for every study; return the trajectories by (study, run_id)."""
    trajectories: dict = {}
    frames = {}
    frames["fig3"] = _simulate_study(
        "fig3",
        [
            _simulated(tl.InitialAttitude(roll_deg=30.0), tl.Uniform(15.0)),
            _simulated(tl.InitialAttitude(roll_deg=60.0), tl.Uniform(25.0)),
        ],
        trajectories,
    )
    frames["fig4"] = _simulate_study(
        "fig4",
        [
            _simulated(tl.InitialAttitude(), tl.Exponential(c_over_n=cn))
            for cn in (0.6, 0.7, 0.74, 0.76, 0.8, 0.95)
        ],
        trajectories,
    )
    rates = np.arange(9.0, 20.01, 0.25)  # around the k = 3, 4, 5 extrema (17.8, 13.4, 10.7)
    frames["fig5"] = _simulate_study(
        "fig5",
        [
            _simulated(tl.InitialAttitude(roll_deg=roll), tl.Uniform(float(b)))
            for roll in (0.0, 10.0)
            for b in rates
        ],
    )
    frames["fig6"] = _simulate_study(
        "fig6",
        [
            _simulated(tl.InitialAttitude(pitch_deg=-aa, roll_deg=ga), tl.FullLength())
            for aa in (0.0, 20.0, 80.0)
            for ga in (0.0, 15.0, 30.0, 45.0, 60.0)
        ],
    )
    frames["fig7"] = _simulate_study(
        "fig7",
        [
            _simulated(tl.InitialAttitude(roll_deg=roll), tl.Uniform(float(b)))
            for roll in (10.0, 30.0)
            for b in range(2, 51, 8)
        ],
    )
    frames["table1"] = _simulate_study(
        "table1",
        [
            Case(ELLIPTIC, tl.InitialOrbit(6818.0, e), tl.PrescribedRelease(0.1, "local"))
            for e in (0.0, 0.01, 0.05, 0.1, 0.5)
        ],
    )
    for study, df in frames.items():
        (data_dir / study).mkdir(parents=True, exist_ok=True)
        df.to_parquet(data_dir / study / "metrics.parquet", index=False)
    return trajectories


def reader(trajectories):
    def read_state(path: Path) -> dict:
        return trajectories[(path.parent.parent.parent.name, path.parent.name)]

    return read_state


@pytest.fixture(scope="session")
def study_data(tmp_path_factory):
    data_dir = tmp_path_factory.mktemp("data")
    return data_dir, make_study_data(data_dir)


@pytest.fixture(scope="session")
def report(study_data, tmp_path_factory):
    data_dir, trajectories = study_data
    reports_dir = tmp_path_factory.mktemp("reports")
    paths = build_report(data_dir, reports_dir, read_state=reader(trajectories))
    claims = json.loads((reports_dir / "claims.json").read_text())
    return reports_dir, paths, {c["id"]: c for c in claims}


@pytest.fixture(scope="session")
def read_state_of():
    """``read_state_of(trajectories)``: a report trajectory reader over the study data."""
    return reader


def copy_data(data_dir: Path, tmp_path: Path, studies=None) -> Path:
    target = tmp_path / "data"
    for study_dir in data_dir.iterdir():
        if studies is None or study_dir.name in studies:
            shutil.copytree(study_dir, target / study_dir.name)
    target.mkdir(exist_ok=True)
    return target


def read_claims(reports_dir: Path) -> dict:
    """``claims.json`` by id, refusing non-standard JSON (NaN, Infinity)."""
    text = (reports_dir / "claims.json").read_text()

    def reject(constant):
        raise ValueError(f"non-standard JSON constant {constant}")

    return {c["id"]: c for c in json.loads(text, parse_constant=reject)}


@pytest.fixture(scope="session")
def copied():
    """``copied(data_dir, tmp_path, studies=None)``: a copy of (some of) the study data."""
    return copy_data


@pytest.fixture(scope="session")
def claims_of():
    """``claims_of(reports_dir)``: the claims by id."""
    return read_claims
