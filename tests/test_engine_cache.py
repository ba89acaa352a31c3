"""The fast engine's compiled-code cache: it follows the equations and trusts no one else.

Each test runs the engine in a fresh interpreter with its own ``TETHERLIFT_CACHE``, so that the
cache is really written to and read from disk.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

import tetherlift

PACKAGE = Path(tetherlift.__file__).resolve().parent
PITCH_TERM = "- 1.5 * inv_r3 * sin2a * (1.0 + s * cg2)"

GAINS = """
import importlib, json, os, warnings
tl = importlib.import_module(os.environ.get("PACKAGE", "tetherlift"))
warnings.simplefilter("always")
system = tl.TetherSystem(86_000, 23_100, 500, 10, 100)
gains = {}
for engine, options in (("heyoka", tl.HeyokaOptions()),
                        ("scipy", tl.ScipyOptions(rtol=1e-12, atol=1e-14))):
    result = tl.simulate(system, tl.InitialOrbit(7516.0), tl.InitialAttitude(), tl.Uniform(15.0),
                         options)
    assert result.engine == engine
    gains[engine] = result.apogee_gain_km
print(json.dumps(gains))
"""


def gains(cache: Path, copy: Path | None = None) -> tuple[dict, str]:
    """Gains of both engines, from the installed package or from a copy at ``copy``."""
    env = {**os.environ, "TETHERLIFT_CACHE": str(cache)}
    if copy is not None:  # imported under its own name: the installed package stays out
        env.update(PYTHONPATH=str(copy.parent), PACKAGE=copy.name)
    out = subprocess.run(
        [sys.executable, "-c", GAINS], env=env, capture_output=True, text=True, timeout=300
    )
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout), out.stderr


def test_an_edited_equation_reaches_the_fast_engine_through_a_warm_cache(tmp_path):
    cache = tmp_path / "cache"
    before, _ = gains(cache)  # compiles the unedited Eq. (2) and stores it
    assert any((cache / "heyoka").iterdir())
    assert before["heyoka"] == pytest.approx(before["scipy"], rel=1e-9)

    # The same package with one coefficient of the pitch equation changed, same cache.
    edited = tmp_path / "tetherlift_edited"
    shutil.copytree(PACKAGE, edited, ignore=shutil.ignore_patterns("__pycache__"))
    dynamics = edited / "dynamics.py"
    text = dynamics.read_text()
    assert text.count(PITCH_TERM) == 1
    dynamics.write_text(text.replace(PITCH_TERM, PITCH_TERM.replace("1.5", "1.6")))
    after, _ = gains(cache, copy=edited)

    assert abs(after["scipy"] - before["scipy"]) > 1.0  # the edit changes the physics ...
    assert after["heyoka"] == pytest.approx(after["scipy"], rel=1e-9)  # ... and both engines


def test_a_cache_others_can_write_is_refused(tmp_path):
    cache = tmp_path / "cache"
    (cache / "heyoka").mkdir(parents=True)
    (cache / "heyoka").chmod(0o777)  # anyone could have planted compiled code here
    result, stderr = gains(cache)
    assert "cache refused" in stderr and "writable by group or others" in stderr
    assert result["heyoka"] == pytest.approx(result["scipy"], rel=1e-9)
    assert list((cache / "heyoka").iterdir()) == []  # nothing read, nothing written


@pytest.mark.skipif(os.getuid() != 0, reason="changing a directory's owner needs root")
def test_a_cache_owned_by_someone_else_is_refused(tmp_path):
    cache = tmp_path / "cache"
    (cache / "heyoka").mkdir(parents=True, mode=0o700)
    os.chown(cache / "heyoka", 65534, 65534)  # nobody
    _, stderr = gains(cache)
    assert "cache refused" in stderr and "owned by uid 65534" in stderr
    assert list((cache / "heyoka").iterdir()) == []


def test_a_new_cache_is_private(tmp_path):
    cache = tmp_path / "cache"
    gains(cache)
    assert (cache / "heyoka").stat().st_mode & 0o777 == 0o700
