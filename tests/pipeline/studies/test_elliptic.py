"""``+study=elliptic``: the release point against Kepler's equation, Table 1's values, and a
small study end to end."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys

import pytest
from invariants import prescribed_release_orbit

import tetherlift as tl
from pipeline.app import compose_plain
from pipeline.report.elliptic import true_anomaly_after_deg
from pipeline.studies.sweep import expand_study


def test_the_sweep():
    runs, swept = expand_study(compose_plain("+study=elliptic"))
    assert swept == ["orbit.eccentricity", "orbit.true_anomaly_deg"] and len(runs) == 6 * 24
    assert {r["system"]["payload_mass_kg"] for r in runs} == {500.0}


@pytest.mark.parametrize(("e", "nu0"), [(0.1, 0.0), (0.3, 200.0), (0.5, 100.0)])
def test_release_anomaly_from_keplers_equation_matches_the_simulated_cm(elliptic_system, e, nu0):
    """The report's release point (Kepler's equation at the release time) against the
    simulated c.m.'s own true anomaly at release: the tether perturbs it only slightly."""
    orbit = tl.InitialOrbit(6818.0, e, nu0)
    result = tl.simulate(elliptic_system, orbit, tl.InitialAttitude(), tl.Uniform(10.0),
                         sample_dt_s=60.0)  # fmt: skip
    assert result.released
    simulated = math.degrees(result.trajectory.theta_rad[-1]) % 360.0
    kepler = true_anomaly_after_deg(nu0, e, result.release_time_s, orbit.mean_motion_rad_s)
    assert abs((kepler - simulated + 180.0) % 360.0 - 180.0) < 0.05
    # and on a circle the anomaly grows at the mean motion
    assert true_anomaly_after_deg(30.0, 0.0, 1000.0, 1e-3) == pytest.approx(30 + math.degrees(1))


def test_keplers_equation_on_arrays_solves_each_element():
    """The report solves Kepler's equation for every run at once: each element's true
    anomaly satisfies it (independently: back to the mean anomaly), and NaN stays NaN."""
    import numpy as np

    rng = np.random.default_rng(3)
    nu0 = rng.uniform(0.0, 360.0, 2000)
    e = rng.choice([0.0, 0.05, 0.3, 0.7, 0.95], nu0.size)
    t_s, n = rng.uniform(0.0, 2e4, nu0.size), 1e-3
    t_s[::50] = math.nan  # runs without a release
    nu = true_anomaly_after_deg(nu0, e, t_s, n)

    def mean_anomaly(nu_deg, e):
        half = np.radians(nu_deg) / 2
        big_e = 2.0 * np.arctan2(np.sqrt(1 - e) * np.sin(half), np.sqrt(1 + e) * np.cos(half))
        return big_e - e * np.sin(big_e)

    done = mean_anomaly(nu, e) - mean_anomaly(nu0, e)  # the mean anomaly swept, mod 2 pi
    wanted = n * t_s
    ok = np.isfinite(t_s)
    assert np.all(np.isnan(nu[~ok])) and np.all((nu[ok] >= 0.0) & (nu[ok] < 360.0))
    miss = (done[ok] - wanted[ok] + math.pi) % (2 * math.pi) - math.pi
    assert np.max(np.abs(miss)) < 1e-9
    one = true_anomaly_after_deg(float(nu0[1]), float(e[1]), float(t_s[1]), n)
    assert isinstance(one, float) and one == pytest.approx(nu[1], abs=1e-12)


def test_small_study_end_to_end(tmp_path):
    args = ["+study=elliptic", "study.sweep.orbit.eccentricity=[0.0, 0.2]",
            "study.sweep.orbit.true_anomaly_deg=[0.0, 90.0, 180.0, 270.0]",
            "paths.data=d", "paths.reports=r"]  # fmt: skip
    out = subprocess.run([sys.executable, "-m", "pipeline", *args], cwd=tmp_path,
                         capture_output=True, text=True, timeout=300,
                         env={**os.environ, "PYTHONUNBUFFERED": "1"})  # fmt: skip
    assert out.returncode == 0, out.stderr
    summary = json.loads((tmp_path / "r/elliptic_summary.json").read_text())
    assert summary["runs"] == 8
    for e in ("0", "0.2"):
        entry = summary["by_eccentricity"][e]
        # Table 1's release, written out independently of tetherlift's release code.
        table1 = prescribed_release_orbit((1e5, 500.0, 500.0), 100.0, 6818.0, float(e), 0.1,
                                          tl.MU_EARTH_KM3_S2)  # fmt: skip
        assert entry["table1_prescribed"]["apogee_gain_from_perigee_km"] == pytest.approx(
            table1.apogee - 6818.0, rel=1e-7
        )
        assert 0.0 <= entry["best"]["release_true_anomaly_deg"] < 360.0
    index = (tmp_path / "r/index.md").read_text()
    assert "Where to start deploying on an elliptic orbit" in index
    assert (tmp_path / "r/elliptic.png").is_file()
