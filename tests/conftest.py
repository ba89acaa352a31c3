"""Shared fixtures: the paper's two systems, the README's plug-in scheme."""

import importlib.util
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

import tetherlift as tl


@pytest.fixture(scope="session")
def circular_system() -> tl.TetherSystem:
    """Circular case of the paper: 86,000 / 23,100 / 500 kg, 10 m to 100 km."""
    return tl.TetherSystem(86_000.0, 23_100.0, 500.0, initial_length_m=10.0, max_length_km=100.0)


@pytest.fixture(scope="session")
def circular_orbit() -> tl.InitialOrbit:
    """R = 7516 km, e = 0."""
    return tl.InitialOrbit(7516.0, 0.0)


@pytest.fixture(scope="session")
def elliptic_system() -> tl.TetherSystem:
    """Table 1 system: 1e5 / 500 / 500 kg, l_max = 100 km."""
    return tl.TetherSystem(1e5, 500.0, 500.0, initial_length_m=10.0, max_length_km=100.0)


EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


@pytest.fixture(scope="session")
def two_rate() -> type:
    """The README's plug-in scheme (examples/two_rate), registered in this process."""
    path = EXAMPLES / "two_rate" / "two_rate.py"
    spec = importlib.util.spec_from_file_location("two_rate", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules["two_rate"] = module
    spec.loader.exec_module(module)
    if "two-rate" not in tl.SCHEMES:
        tl.SCHEMES.register("two-rate", module.TwoRate)
    return tl.SCHEMES["two-rate"]


@pytest.fixture(scope="session")
def two_rate_installed(tmp_path_factory) -> dict[str, str]:
    """An environment in which the two-rate example is installed as a real distribution:
    its module and a ``*.dist-info`` with its entry point on ``PYTHONPATH``, as pip would
    leave them (nothing is installed into the venv)."""
    site = tmp_path_factory.mktemp("site")
    shutil.copy(EXAMPLES / "two_rate" / "two_rate.py", site / "two_rate.py")
    info = site / "tetherlift_two_rate-0.1.0.dist-info"
    info.mkdir()
    (info / "METADATA").write_text(
        "Metadata-Version: 2.1\nName: tetherlift-two-rate\nVersion: 0.1.0\n"
    )
    (info / "entry_points.txt").write_text("[tetherlift.schemes]\ntwo-rate = two_rate:TwoRate\n")
    return {**os.environ, "PYTHONPATH": str(site)}


@pytest.fixture(scope="session")
def rrd_verify():
    """``rerun rrd verify PATH`` (the SDK's CLI): every column deserializes as its component
    (no null instances inside a row), and the footer's manifest is there."""

    def verify(path) -> subprocess.CompletedProcess:
        rerun = os.path.join(os.path.dirname(sys.executable), "rerun")
        return subprocess.run([rerun, "rrd", "verify", str(path)], capture_output=True,
                              text=True, timeout=120)  # fmt: skip

    return verify


def run_cli(*args: str, cwd: Path, timeout: float = 300, env=None):
    """``python -m pipeline ARGS`` in ``cwd``, as a user runs it."""
    import subprocess

    return subprocess.run(
        [sys.executable, "-m", "pipeline", *args],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=timeout,
        env={**os.environ, "PYTHONUNBUFFERED": "1", **(env or {})},
    )


@pytest.fixture(scope="session")
def cli():
    """``cli(*args, cwd=...)``: run the command line (see :func:`run_cli`)."""
    return run_cli


@pytest.fixture
def command(monkeypatch, capsys):
    """``command(*args, cwd=...)``: ``python -m pipeline ARGS`` called in this process
    (:func:`pipeline.app.run`, what ``__main__`` calls) in ``cwd``; a
    :class:`subprocess.CompletedProcess` as :func:`run_cli` gives. For what a command says,
    without a new interpreter each time; what only a process shows (a signal, its exit, its
    imports) is :func:`run_cli`'s. A warning is printed as Python prints it, not recorded."""
    import subprocess
    import warnings

    from pipeline.app import run

    def show(message, category, filename, lineno, file=None, line=None):
        sys.stderr.write(warnings.formatwarning(message, category, filename, lineno, line))

    def call(*args: str, cwd: Path) -> subprocess.CompletedProcess:
        monkeypatch.chdir(cwd)
        capsys.readouterr()
        with warnings.catch_warnings():
            warnings.simplefilter("default")
            warnings.showwarning = show
            code = run(list(args))
        out = capsys.readouterr()
        return subprocess.CompletedProcess(list(args), code, out.out, out.err)

    return call


@pytest.fixture
def tmpfs(tmp_path):
    """``tmpfs(size)``: a new tmpfs of ``size`` (as ``mount`` writes it: ``"2m"``) under
    ``tmp_path``, unmounted after the test; the test is skipped where the machine allows no
    mount (not root). A disk that fills up for real, for the tests of a full disk."""
    import subprocess

    mounts: list[Path] = []

    def make(size: str) -> Path:
        mount = tmp_path / f"disk{len(mounts)}"
        mount.mkdir()
        made = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(mount)],
                              capture_output=True)  # fmt: skip
        if made.returncode != 0:
            pytest.skip(f"cannot mount a tmpfs here: {made.stderr.decode().strip()}")
        mounts.append(mount)
        return mount

    yield make
    for mount in mounts:
        subprocess.run(["umount", "-l", str(mount)], check=False)


def pytest_addoption(parser):
    parser.addoption(
        "--long",
        action="store_true",
        default=False,
        help="the fault harnesses (tests/faults/) sweep every fail and kill point, not a "
        "spread of them (hours, not minutes)",
    )


def pytest_configure(config):
    config.addinivalue_line(
        "markers",
        "harness: a failpoint or kill-point harness of tests/faults/ (every point with --long)",
    )
    config.addinivalue_line(
        "markers",
        "slow: seconds or more (a command in a new process, a cluster, a study computed, a "
        "symbolic derivation): `pytest -m 'not slow'` is the quick inner loop, CI runs all",
    )


#: Fixtures that start what takes seconds: a command in a new interpreter, a Dask cluster,
#: the fault harnesses' shim, a plug-in installed, a tmpfs filled up.
SLOW_FIXTURES = {"cli", "cluster", "shim", "rrd_verify", "tmpfs", "lhs_env", "two_rate_installed"}


#: Modules whose tests compute studies end to end (every test of them is ``slow``).
SLOW_MODULES = {
    "test_bench", "test_cache_entries", "test_cleanup", "test_dask", "test_elliptic",
    "test_faults", "test_fidelity", "test_flexible", "test_headlines", "test_journal_order",
    "test_kept_files", "test_optimize", "test_pipeline", "test_plugins", "test_progress",
    "test_replay", "test_reproduction", "test_run_id", "test_runner", "test_transient",
    "test_report_artefacts", "test_report_freshness", "test_report_looks",
    "test_report_partial", "test_report_reads_the_store", "test_report_scale",
    "test_report_storage", "test_report_verdicts", "test_report_claims_recomputed",
    "test_study_overrides", "test_compose_cache",
}  # fmt: skip


def pytest_collection_modifyitems(config, items):
    """``slow``: a test of a slow module, or using a slow fixture, or a harness, without
    saying so; any other test says it (``@pytest.mark.slow``)."""
    for item in items:
        fixtures = set(getattr(item, "fixturenames", ()))
        module = Path(str(item.fspath)).stem
        if SLOW_FIXTURES & fixtures or module in SLOW_MODULES or item.get_closest_marker("harness"):
            item.add_marker(pytest.mark.slow)
