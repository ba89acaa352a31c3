"""Reading what the pipeline wrote: ``DATA/STUDY/metrics.parquet`` and the trajectories.

No simulation is run here. Trajectories (Figs. 3-4) are read with ``read_state(path)``, by
default :func:`pipeline.sinks.mcap.read_state_series` (imported lazily); a test may
inject any callable returning the arrays ``t_s, alpha_rad, gamma_rad, ...`` by name.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

import tetherlift as tl

from .freshness import column_names, file_digest, metrics_path, studies_with_data

log = logging.getLogger(__name__)


ReadState = Callable[[Path], dict]

_TEXT_COLUMNS = ("run_id", "study", "status", "status_reason", "deployment.scheme", "release.mode")


def trajectory_path(data_dir: Path, study: str, run_id: str) -> Path:
    """The run's MCAP file, where the report reads trajectories (the ``mcap`` sink's file)."""
    from pipeline.sinks import SINKS

    return Path(data_dir) / study / "runs" / str(run_id) / SINKS["mcap"].file_name


def study_config(data_dir: Path, study: str) -> dict:
    """The resolved study config a metrics table was written with (its provenance; ``{}``
    when the table has none)."""
    try:
        from pipeline.store.journal import read_provenance

        return read_provenance(metrics_path(data_dir, study)).get("study_config") or {}
    except (ImportError, OSError, KeyError, ValueError) as exc:
        log.warning("%s: no provenance in the metrics table (%s)", study, exc)
        return {}


def load_metrics(
    data_dir: Path, study: str, columns: list[str] | None = None
) -> pd.DataFrame | None:
    """The study's metrics table (only ``columns`` of it, those it has, when given), or
    ``None`` when the study has no data (or no rows)."""
    import pyarrow.parquet as pq

    names = column_names(data_dir, study)
    if names is None:
        return None
    wanted = names if columns is None else [c for c in columns if c in names]
    with pq.ParquetFile(metrics_path(data_dir, study)) as file:
        # Column by column, each kept as its own block (no consolidating copy): the peak is
        # the frame once, not the frame and its Arrow table.
        df = pd.DataFrame({c: _column(file, c) for c in wanted}, copy=False)
    if columns is None and "status_reason" not in df.columns:
        df["status_reason"] = ""
    return df


def _column(file, name: str) -> pd.Series:
    column = file.read(columns=[name]).column(0).to_pandas()
    if name in _TEXT_COLUMNS:
        return column.fillna("").astype(str)
    if column.dtype == object:
        converted = pd.to_numeric(column, errors="coerce")
        if converted.notna().sum() == column.notna().sum():
            return converted
    return column


def default_read_state(path: Path) -> dict:
    """Read a trajectory with the MCAP sink (imported only when a trajectory is needed)."""
    from pipeline.sinks.mcap import read_state_series

    if not Path(path).is_file():
        raise FileNotFoundError(path)
    return read_state_series(path)


def released(df: pd.DataFrame) -> pd.DataFrame:
    """The released runs of ``df`` (``df`` itself when all are: a million-row table is not
    copied to be read; callers do not modify what they are given)."""
    mask = (df["status"] == tl.RELEASED).to_numpy()
    return df if mask.all() else df[mask]


def orbit_of(row) -> tl.InitialOrbit:
    e = row.get("orbit.eccentricity", 0.0)
    return tl.InitialOrbit(float(row["orbit.perigee_radius_km"]), 0.0 if pd.isna(e) else float(e))


def system_of(row) -> tl.TetherSystem:
    return tl.TetherSystem(
        float(row["system.orbiter_mass_kg"]),
        float(row["system.payload_mass_kg"]),
        float(row["system.tether_mass_kg"]),
        float(row["system.initial_length_m"]),
        float(row["system.max_length_km"]),
    )


def mean_motion(row) -> float:
    return orbit_of(row).mean_motion_rad_s


def _present(row, name: str) -> float | None:
    value = row.get(name, None)
    if value is None or pd.isna(value):
        return None
    return float(value)


def span_of(row) -> tl.Span:
    system = system_of(row)
    return tl.Span(system.initial_length_m, system.max_length_m, mean_motion(row))


def scheme_of(row) -> tl.DeploymentScheme:
    """The row's deployment scheme, from its ``deployment.*`` columns."""
    name = str(row["deployment.scheme"])
    prefix = "deployment."
    fields = {
        k[len(prefix) :]: _present(row, k)
        for k in row.index
        if k.startswith(prefix) and k != "deployment.scheme"
    }
    known = tl.validation.field_specs(tl.SCHEMES[name])
    return tl.make_scheme(name, **{k: v for k, v in fields.items() if k in known})


def c_over_n(row) -> float:
    """Exponential ``c/n``: the ``c_over_n`` column, else from the row's scheme (Eq. 18)."""
    value = _present(row, "c_over_n")
    if value is not None:
        return value
    scheme = scheme_of(row)
    return scheme.growth_rate_per_s(span_of(row)) / mean_motion(row)


def deployment_end_s(row) -> float:
    """The row's end of deployment: its metric, else the scheme's duration."""
    value = _present(row, "deployment_end_s")
    if value is not None:
        return value
    return float(scheme_of(row).duration_s(span_of(row)))


def most_common_row(df: pd.DataFrame, columns: list[str]) -> pd.Series:
    """The first row carrying the most frequent combination of ``columns`` (the study's
    system; of equally frequent ones, the first to appear). Vectorised: a million rows in a
    fraction of a second."""
    codes = df[columns].round(9).groupby(columns, dropna=False, sort=False).ngroup().to_numpy()
    best = int(np.bincount(codes).argmax())
    return df.iloc[int(np.flatnonzero(codes == best)[0])]


SYSTEM_COLUMNS = [
    "system.orbiter_mass_kg",
    "system.payload_mass_kg",
    "system.tether_mass_kg",
    "system.initial_length_m",
    "system.max_length_km",
    "orbit.perigee_radius_km",
    "orbit.eccentricity",
]


@dataclass
class ReportData:
    """Lazy, cached access to every study's metrics and trajectories under ``data_dir``."""

    data_dir: Path
    read_state: ReadState | None = None
    _metrics: dict = field(default_factory=dict)
    _trajectories: dict = field(default_factory=dict)
    _differences: dict = field(default_factory=dict)
    _memo: dict = field(default_factory=dict)
    trajectory_problems: list[str] = field(default_factory=list)
    #: ``{study: {path: sha256 or None}}`` of every file read but the metrics tables, hashed
    #: before it is read (:mod:`pipeline.report.freshness`).
    inputs: dict[str, dict[str, str | None]] = field(default_factory=dict)

    def input(self, study: str, path: Path) -> Path:
        """``path``, a file ``study``'s report reads: its digest is recorded first."""
        self.inputs.setdefault(study, {})[str(Path(path).resolve())] = file_digest(path)
        return Path(path)

    def metrics(self, study: str, columns: list[str] | None = None) -> pd.DataFrame | None:
        """The study's metrics table, or ``None`` (no data, or no rows). With ``columns``,
        only those of them the table has: a figure of a million-row sweep reads the dozen
        columns it plots, not the forty the table holds. Each column is read once."""
        if study not in self._metrics:
            self._metrics[study] = _Columns.open(self.data_dir, study)
        table = self._metrics[study]
        return None if table is None else table.frame(columns)

    def forget(self) -> None:
        """Let go of every table, trajectory and measurement read so far (they are read again
        if asked for): the report builds one study at a time, and a million-row study's
        columns need not stay in memory beside the next one's."""
        self._metrics.clear()
        self._trajectories.clear()
        self._memo.clear()

    def studies_with_data(self) -> list[str]:
        return studies_with_data(self.data_dir)

    def memo(self, key: Any, compute: Callable[[], Any]) -> Any:
        """``compute()``, once per ``key`` for this build (a figure's measurements serve both
        its render and its claims)."""
        if key not in self._memo:
            self._memo[key] = compute()
        return self._memo[key]

    def study_config(self, study: str) -> dict[str, Any]:
        """The resolved config the study's table was written with (its provenance), ``{}``
        when it has none: what a section reads its study kind's spec from."""
        from pipeline.store.journal import read_provenance

        try:
            config = read_provenance(metrics_path(self.data_dir, study)).get("study_config")
        except (OSError, KeyError, ValueError, TypeError):
            return {}
        return config if isinstance(config, dict) else {}

    def configuration_differences(self, study: str) -> list[tuple[str, Any, Any]] | None:
        """``(key, value here, value in the paper's study)`` for every key that decides the
        numbers (the run sections and ``study.*``) and differs from ``+study=STUDY`` as
        ``conf/study/`` gives it; ``None`` when the table records no configuration."""
        if study not in self._differences:
            self._differences[study] = _differences(self.data_dir, study)
        return self._differences[study]

    def trajectory(self, study: str, run_id: str) -> dict[str, np.ndarray] | None:
        """The run's trajectory arrays, or ``None`` (the reason is logged once)."""
        key = (study, str(run_id))
        if key not in self._trajectories:
            reader = self.read_state or default_read_state
            path = self.input(study, trajectory_path(self.data_dir, study, run_id))
            try:
                raw = reader(path)
                self._trajectories[key] = (
                    None if raw is None else {k: np.asarray(v) for k, v in dict(raw).items()}
                )
            except ImportError as exc:
                self._note(f"trajectory reader unavailable ({exc})")
                self._trajectories[key] = None
            except (OSError, KeyError, ValueError) as exc:
                self._note(f"{study}/{run_id}: no trajectory ({type(exc).__name__}: {exc})")
                self._trajectories[key] = None
        return self._trajectories[key]

    def _note(self, message: str) -> None:
        if message not in self.trajectory_problems:
            self.trajectory_problems.append(message)
            log.warning(message)


@dataclass
class _Columns:
    """A study's metrics table, read a column at a time as figures ask for them."""

    data_dir: Path
    study: str
    names: list[str]
    read: dict[str, pd.Series] = field(default_factory=dict)

    @classmethod
    def open(cls, data_dir: Path, study: str) -> _Columns | None:
        names = column_names(data_dir, study)
        return None if names is None else cls(data_dir, study, names)

    def frame(self, columns: list[str] | None) -> pd.DataFrame:
        wanted = self.names if columns is None else [c for c in columns if c in self.names]
        missing = [c for c in wanted if c not in self.read]
        if missing:
            self.read.update(load_metrics(self.data_dir, self.study, missing).items())
        df = pd.DataFrame({c: self.read[c] for c in wanted}, copy=False)
        if "status_reason" not in self.names and (columns is None or "status_reason" in columns):
            df["status_reason"] = ""
        return df


#: ``configuration`` of a claim whose study data were computed with the paper's study config.
PAPER_CONFIGURATION = "paper"


def _differences(data_dir: Path, study: str) -> list[tuple[str, Any, Any]] | None:
    """What the table's provenance says differs from the paper's configuration of
    ``study`` (recorded when it was planned), or None where it says nothing. Data computed
    before the study's files were edited (:func:`pipeline.config.sources.study_sources_digest`)
    are not the paper's as the files now give it."""
    from pipeline.config.sources import study_sources_digest
    from pipeline.store.journal import read_provenance

    try:
        stored = read_provenance(metrics_path(data_dir, study))
    except (OSError, KeyError, ValueError, TypeError):
        return None
    paper = stored.get("paper_configuration")
    if not isinstance(paper, Mapping) or not isinstance(stored.get("study_config"), Mapping):
        return None
    if paper.get("sources_sha256") != study_sources_digest(study):
        return [(f"conf/study/{study}.yaml", "as these data were computed", "edited since")]
    return [(k, here, there) for k, here, there in paper.get("differences") or []]


def configuration_note(data: ReportData, study: str, limit: int = 6) -> str:
    """``"paper"``, ``"not recorded"``, or ``"differs: KEY = VALUE (paper's study: VALUE); ..."``
    (at most ``limit`` keys)."""
    differences = data.configuration_differences(study)
    if differences is None:
        return "not recorded"
    if not differences:
        return PAPER_CONFIGURATION
    shown = [f"{k} = {_text(v)} (paper's study: {_text(p)})" for k, v, p in differences[:limit]]
    more = len(differences) - limit
    return "differs: " + "; ".join(shown) + (f"; and {more} more" if more > 0 else "")


def _text(value: Any) -> str:
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k}: {_text(v)}" for k, v in value.items()) + "}"
    if isinstance(value, list):
        return "[" + ", ".join(_text(v) for v in value) + "]"
    if isinstance(value, float):
        return f"{value:g}"
    return str(value)
