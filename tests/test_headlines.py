"""Every headline the pipeline states, checked against the data it states it from.

Each study is run small, from the command line as a user runs it, and each conclusion it
writes is recomputed here from the stored tables with a few lines of this file's own, never
with the function that produced it:

- the optimizer's ``best.json``: every trial's value and feasibility from its runs in
  ``metrics.parquet`` (the nominal run's objective, or the percentile over the dispersed
  samples, a lost sample counting as -inf), the best the highest feasible of them;
- the elliptic study's best and worst start: the highest and lowest gain of its table;
- the sensitivity ranking and its "dominates" headline: Sobol' indices estimated here from
  the table's runs (Saltelli's groups found by their parameter values);
- the released orbit: its elements against the payload's energy and angular momentum, from
  the state at the release (``tests/invariants.py``).
"""

from __future__ import annotations

import json
import math
import re
import warnings

import numpy as np
import pandas as pd
import pytest
from invariants import kepler_orbit, rigid_tether_points

import tetherlift as tl
from tetherlift.engines import RIGID

# --- the optimizer ------------------------------------------------------------------------

OPTIMIZE = [
    "+study=optimize", "study.optimize.batch=4", "study.optimize.samples=4",
    "study.optimize.designs.uniform.trials=8", "study.optimize.designs.uniform.robust_trials=4",
    "study.optimize.designs.profile.trials=4", "study.optimize.designs.profile.robust_trials=0",
    "outputs.sinks=[mcap]",
]  # fmt: skip


@pytest.fixture(scope="module")
def optimized(cli, tmp_path_factory):
    root = tmp_path_factory.mktemp("optimize")
    out = cli(*OPTIMIZE, "paths.data=d", "paths.reports=r", cwd=root)
    assert out.returncode == 0, out.stderr
    study = root / "d/optimize"
    best = json.loads((study / "best.json").read_text())
    trials = pd.read_parquet(study / "trials.parquet")
    runs = pd.read_parquet(study / "metrics.parquet").drop_duplicates("run_id", keep="last")
    return best, trials, runs.set_index("run_id")


def _trial_outcome(rows: pd.DataFrame, ids: list[str], objective: str, spec: dict):
    """``(value, feasible)`` of a trial, recomputed from its runs: released and taut runs
    count (a refused sample has no run), within the constraints; the nominal is its one run,
    the robust the percentile of the samples with the lost ones at -inf."""
    found = [rows.loc[i] if i in rows.index else None for i in ids]
    kept = [r is not None and r["status"] == "released" and r["taut"] == 1.0 for r in found]
    values = [r[spec["objective"]] if k else -math.inf for r, k in zip(found, kept, strict=True)]

    def within(r) -> bool:
        return all((low is None or r[m] >= low) and (high is None or r[m] <= high)
                   for m, (low, high) in spec["constraints"].items())  # fmt: skip

    if objective == "nominal":
        return float(values[0]), bool(kept[0] and within(found[0]))
    value = float(np.percentile(values, spec["percentile"]))
    ok = math.isfinite(value) and all(within(r) for r, k in zip(found, kept, strict=True) if k)
    return value, ok


def test_the_optimizers_best_is_the_highest_feasible_trial_of_its_runs(optimized):
    best, trials, runs = optimized
    spec = {"objective": best["objective"], "percentile": best["percentile"],
            "constraints": best["constraints"]}  # fmt: skip
    checked = 0
    for design, entries in best["designs"].items():
        for objective, entry in entries.items():
            mine = trials[(trials["design"] == design) & (trials["objective"] == objective)
                          & (trials["state"] == "COMPLETE")]  # fmt: skip
            outcomes = {
                int(t["trial"]): _trial_outcome(runs, t["run_ids"].split(","), objective, spec)
                for _, t in mine.iterrows()
            }
            feasible = {k: v for k, (v, ok) in outcomes.items() if ok}
            assert entry["trials"] == len(mine)
            assert entry["feasible_trials"] == len(feasible)
            if not feasible:
                assert "parameters" not in entry
                continue
            top = max(feasible.values())
            assert len([v for v in feasible.values() if v == top]) == 1  # no tie to blur it
            winner = next(k for k, v in feasible.items() if v == top)
            assert (entry["trial"], entry["value"]) == (winner, pytest.approx(top, rel=1e-12))
            assert len(set(feasible.values())) >= 2, "too few feasible trials to rank"
            row = mine[mine["trial"] == winner].iloc[0]
            params = {k[len("param."):]: row[k] for k in mine.columns
                      if k.startswith("param.") and not pd.isna(row[k])}  # fmt: skip
            assert entry["parameters"] == pytest.approx(params, rel=1e-12)
            nominal = runs.loc[entry["nominal_run_id"]]
            for name, value in entry["nominal"].items():
                if value is not None:
                    assert value == pytest.approx(float(nominal[name]), rel=1e-12), name
            if objective == "robust":  # evaluated again: the trial's own samples
                assert entry["dispersed"]["value"] == pytest.approx(top, rel=1e-12)
            checked += 1
    assert checked >= 3  # both designs' nominal bests and a robust one


def test_the_robust_best_is_the_percentile_of_its_samples(optimized):
    """The robust best's value, and every robust trial's, is the percentile of its own K
    samples' gains (linear interpolation between order statistics, written out here)."""
    best, trials, runs = optimized
    robust = trials[(trials["objective"] == "robust") & (trials["state"] == "COMPLETE")]
    assert len(robust) >= 4
    p = best["percentile"] / 100.0
    for _, t in robust.iterrows():
        ids = t["run_ids"].split(",")
        assert len(ids) == best["samples"]
        gains = []
        for i in ids:
            r = runs.loc[i] if i in runs.index else None
            ok = r is not None and r["status"] == "released" and r["taut"] == 1.0
            gains.append(float(r[best["objective"]]) if ok else -math.inf)
        x = sorted(gains)
        position = p * (len(x) - 1)
        low, frac = math.floor(position), position - math.floor(position)
        value = x[low] if frac == 0 else x[low] + frac * (x[low + 1] - x[low])
        if math.isfinite(value):
            assert t["value"] == pytest.approx(value, rel=1e-12)
        else:
            assert not t["feasible"]


# --- the elliptic study -------------------------------------------------------------------


@pytest.fixture(scope="module")
def elliptic(cli, tmp_path_factory):
    root = tmp_path_factory.mktemp("elliptic")
    out = cli("+study=elliptic", "study.sweep.orbit.eccentricity=[0.1, 0.3]",
              "study.sweep.orbit.true_anomaly_deg=[0.0, 60.0, 120.0, 180.0, 240.0, 300.0]",
              "paths.data=d", "paths.reports=r", cwd=root)  # fmt: skip
    assert out.returncode == 0, out.stderr
    summary = json.loads((root / "r/elliptic_summary.json").read_text())
    return summary, pd.read_parquet(root / "d/elliptic/metrics.parquet")


def test_the_elliptic_best_and_worst_starts_are_the_tables_extremes(elliptic):
    summary, table = elliptic
    assert set(summary["by_eccentricity"]) == {"0.1", "0.3"}
    for e, entry in summary["by_eccentricity"].items():
        rows = table[(table["orbit.eccentricity"] == float(e)) & (table["status"] == "released")
                     & (table["taut"] == 1.0)]  # fmt: skip
        gains = rows["apogee_gain_from_perigee_km"].to_numpy()
        starts = rows["orbit.true_anomaly_deg"].to_numpy()
        assert len(np.unique(gains)) == len(gains) >= 3
        for label, pick in (("best", np.argmax(gains)), ("worst", np.argmin(gains))):
            assert entry[label]["start_true_anomaly_deg"] == starts[pick], (e, label)
            assert entry[label]["apogee_gain_from_perigee_km"] == pytest.approx(gains[pick])
        assert entry["best"]["apogee_gain_from_perigee_km"] > entry["worst"][
            "apogee_gain_from_perigee_km"]  # fmt: skip
        group = table[table["orbit.eccentricity"] == float(e)]
        at_perigee = group[(group["orbit.true_anomaly_deg"] == 0.0)
                           & (group["status"] == "released")]  # fmt: skip
        assert entry["start_at_perigee_gain_from_perigee_km"] == pytest.approx(
            at_perigee["apogee_gain_from_perigee_km"].iloc[0]
        )


# --- the sensitivity study ----------------------------------------------------------------

SENSITIVITY = ["+study=sensitivity", "study.sensitivity.n=16", "study.sensitivity.bootstrap=20",
               "study.sensitivity.outputs=[apogee_gain_km, release_time_s]"]  # fmt: skip


@pytest.fixture(scope="module")
def sensitivity(cli, tmp_path_factory):
    root = tmp_path_factory.mktemp("sensitivity")
    out = cli(*SENSITIVITY, "paths.data=d", "paths.reports=r", cwd=root)
    assert out.returncode == 0, out.stderr
    summary = json.loads((root / "r/sensitivity_summary.json").read_text())
    index = (root / "r/index.md").read_text()
    return summary, pd.read_parquet(root / "d/sensitivity/metrics.parquet"), index


def _saltelli_groups(table: pd.DataFrame, names: list[str], bounds, n: int, seed: int):
    """The table's rows in Saltelli's order: SALib's own sampler (not the pipeline's) with the
    study's ranges and seed, each sample matched to the row with its parameter values."""
    from SALib.sample import sobol

    problem = {"num_vars": len(names), "names": names, "bounds": [bounds[k] for k in names]}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        x = sobol.sample(problem, n, calc_second_order=False, seed=seed)
    values = table[names].to_numpy(float)
    order = []
    for sample in x:
        close = np.flatnonzero(np.all(np.isclose(values, sample, rtol=1e-10, atol=0), axis=1))
        assert len(close) == 1, sample
        order.append(close[0])
    return table.iloc[order].reset_index(drop=True)


def test_the_sensitivity_ranking_and_headline_are_the_indices(sensitivity):
    """First-order and total indices estimated here (Saltelli's and Jansen's estimators on
    the standardized outputs, the complete groups only) equal the summary's; the headline's
    dominant parameter is the largest total index, the others in its order, the negligible
    ones below 0.01; the index table is ranked by it."""
    summary, table, index = sensitivity
    names = summary["parameters"]
    d = len(names)
    ordered = _saltelli_groups(table, names, summary["bounds"], summary["n"], 20241214)
    for metric, entry in summary["outputs"].items():
        y = np.where(ordered["status"] == "released", ordered[metric], np.nan).reshape(-1, d + 2)
        y = y[np.all(np.isfinite(y), axis=1)]
        assert entry["groups_used"] == len(y) >= 8
        y = (y - y.mean()) / y.std()
        a, b, ab = y[:, 0], y[:, -1], y[:, 1:-1]
        variance = np.var(np.r_[a, b])
        s1 = np.mean(b[:, None] * (ab - a[:, None]), axis=0) / variance
        st = 0.5 * np.mean((a[:, None] - ab) ** 2, axis=0) / variance
        np.testing.assert_allclose(entry["S1"], s1, rtol=1e-5, atol=1e-10)  # 6 digits kept
        np.testing.assert_allclose(entry["ST"], st, rtol=1e-5, atol=1e-10)
        sentence = summary["sentences"][metric]
        ranked = [names[i] for i in np.argsort(-st)]
        assert st[np.argsort(-st)[0]] > st[np.argsort(-st)[1]]  # a clear leader
        assert re.search(r"\*\*(.+?)\*\* dominates", sentence).group(1) == ranked[0], sentence
        then = re.search(r"then (.+?)(;|\.$)", sentence)
        listed = re.findall(r"([\w.]+) \(ST", then.group(1)) if then else []
        assert listed == [k for k in ranked[1:] if st[names.index(k)] >= 0.05][:3], sentence
        small = re.search(r"negligible \(ST < 0.01\): (.+?)(;|\.$)", sentence)
        assert (small.group(1).split(", ") if small else []) == [
            k for k in ranked if st[names.index(k)] < 0.01]  # fmt: skip
        label = {"apogee_gain_km": "apogee gain", "release_time_s": "release time"}[metric]
        rows = [line.split("|")[2].strip() for line in index.splitlines()
                if line.startswith(f"| {label} |")]  # fmt: skip
        assert rows == ranked


# --- the released orbit -------------------------------------------------------------------

CASES = [
    (tl.InitialOrbit(7516.0), tl.InitialAttitude(roll_deg=30.0), tl.Uniform(15.0)),
    (tl.InitialOrbit(7516.0), tl.InitialAttitude(pitch_deg=-40.0, roll_deg=20.0),
     tl.FullLength()),
    (tl.InitialOrbit(6818.0, 0.2), tl.InitialAttitude(roll_deg=15.0), tl.Uniform(12.0)),
    (tl.InitialOrbit(6818.0, 0.1, 90.0), tl.InitialAttitude(pitch_rate=0.3), tl.Uniform(20.0)),
]  # fmt: skip


def _same_orbit(el: tl.OrbitElements, kepler) -> None:
    assert el.perigee_radius_km == pytest.approx(float(kepler.perigee), rel=1e-9)
    assert el.apogee_radius_km == pytest.approx(float(kepler.apogee), rel=1e-9)
    assert el.semimajor_axis_km == pytest.approx(float(kepler.semimajor_axis), rel=1e-9)
    assert el.eccentricity == pytest.approx(float(kepler.eccentricity), rel=1e-8)
    assert el.inclination_deg == pytest.approx(float(kepler.inclination_deg), abs=1e-7)
    np.testing.assert_allclose(el.angular_momentum_km2_s, kepler.angular_momentum, rtol=1e-12)


@pytest.mark.parametrize("engine", list(tl.ENGINES))
@pytest.mark.parametrize("case", range(len(CASES)))
def test_released_orbit_elements_are_the_payloads_energy_and_angular_momentum(
    circular_system, case, engine
):
    """The payload's state at the release (Eq. 5 and its derivative, written out in
    ``tests/invariants.py``, from the trajectory's last sample) is the one the orbit was
    computed from, and every element of the orbit (perigee and apogee radii, semimajor
    axis, eccentricity, inclination: the run's own where the engine returns them, and
    :func:`tetherlift.orbit_elements` of the release state) and every gain in the metrics
    follow from its energy and angular momentum alone."""
    orbit, attitude, scheme = CASES[case]
    system = circular_system
    options = tl.ENGINES[engine].options_type()
    result = tl.simulate(system, orbit, attitude, scheme, options, sample_dt_s=60.0)
    assert result.released
    position, velocity = result.release_position_km, result.release_velocity_kms
    if tl.ENGINES[engine].model == RIGID:  # the payload is where Eq. (5) puts it
        tr = result.trajectory
        a_km, n = orbit.semimajor_axis_km, orbit.mean_motion_rad_s
        y = np.array([tr.R_km[-1] / a_km, tr.R_rate_kms[-1] / (a_km * n), tr.theta_rad[-1],
                      tr.theta_rate[-1], tr.alpha_rad[-1], tr.alpha_rate[-1], tr.gamma_rad[-1],
                      tr.gamma_rate[-1]])  # fmt: skip
        mu2, mu_t = (
            system.payload_mass_kg / system.total_mass_kg,
            system.tether_mass_kg / system.total_mass_kg,
        )
        points = rigid_tether_points(y, system.max_length_km / a_km, 0.0, mu2, mu_t)
        position, velocity = points.positions[-1] * a_km, points.velocities[-1] * a_km * n
        np.testing.assert_allclose(position, result.release_position_km, rtol=1e-9)
        np.testing.assert_allclose(velocity, result.release_velocity_kms, rtol=1e-9)
    else:  # a body of its own: its position is the last bead track's payload
        np.testing.assert_allclose(result.beads.positions_km[-1, 0], position, rtol=1e-9)
    kepler = kepler_orbit(position, velocity, tl.MU_EARTH_KM3_S2)
    for el in (result.release_elements, tl.orbit_elements(position, velocity)):
        if el is not None:  # the batched engine returns the metrics alone
            _same_orbit(el, kepler)
    rp, ra = orbit.perigee_radius_km, orbit.apogee_radius_km
    a0 = orbit.semimajor_axis_km
    assert result.apogee_gain_km == pytest.approx(float(kepler.apogee) - ra, rel=1e-8)
    assert result.apogee_gain_from_perigee_km == pytest.approx(float(kepler.apogee) - rp,
                                                               rel=1e-8)  # fmt: skip
    assert result.semimajor_axis_gain_km == pytest.approx(float(kepler.semimajor_axis) - a0,
                                                          rel=1e-8)  # fmt: skip
    assert result.eccentricity_after == pytest.approx(float(kepler.eccentricity), rel=1e-8)
    assert result.inclination_change_deg == pytest.approx(float(kepler.inclination_deg),
                                                          abs=1e-7)  # fmt: skip


def test_escape_and_bound_orbits_from_random_states():
    """Random states, bound and escaping (``r v^2 / K`` from 0.3 to 3), with every flight
    angle and inclination: the elements from energy and angular momentum."""
    rng = np.random.default_rng(5)
    k = tl.MU_EARTH_KM3_S2
    r = rng.normal(size=(500, 3)) * 7000.0
    speed = np.sqrt(rng.uniform(0.3, 3.0, 500) * k / np.linalg.norm(r, axis=1))
    v = rng.normal(size=(500, 3))
    v *= (speed / np.linalg.norm(v, axis=1))[:, None]
    el = tl.orbit_elements(r, v)
    kepler = kepler_orbit(r, v, k)
    np.testing.assert_allclose(el.perigee_radius_km, kepler.perigee, rtol=1e-8)
    np.testing.assert_allclose(el.eccentricity, kepler.eccentricity, rtol=1e-8, atol=1e-12)
    bound = kepler.energy < 0
    assert 50 < bound.sum() < 450
    np.testing.assert_allclose(el.apogee_radius_km[bound], kepler.apogee[bound], rtol=1e-8)
    assert np.all(np.isinf(el.apogee_radius_km[~bound]))
    np.testing.assert_allclose(el.semimajor_axis_km[bound], kepler.semimajor_axis[bound],
                               rtol=1e-9)  # fmt: skip
    np.testing.assert_allclose(el.inclination_deg, kepler.inclination_deg, atol=1e-7)
