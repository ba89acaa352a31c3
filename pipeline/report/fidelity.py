"""Fidelity (``+study=fidelity``): every rigid-tether conclusion against an elastic tether.

Each case of the study is run with a rigid engine and with the flexible one
(``integrator=flexible``, docs/flexible.md) at several stiffnesses ``EA``. This section pairs
each flexible run with the rigid run of the same case and says by how much the paper's claims
move: the gains at Fig. 5's peak and valley rates, the error of the 7 + 4 delta rule (Eq. 29),
the initial roll's effect, Table 1's growth of the gain with the eccentricity; where the
elastic tether goes slack and whether the rigid model's ``taut`` flag predicted it; the
strain and the tension to size the tether for; and whether the bead count is converged (the
runs at another bead count). Not a paper artefact; its claims are the paper's claims judged
under elasticity, each verdict computed from the data with its criterion stated.

Writes ``fidelity.png/.svg`` and ``fidelity_summary.json``.

The cases: Table 1's are those of Table 1's system and perigee radius (``+study=table1`` as
``conf/study/table1.yaml`` gives it), the others Fig. 5's. Each Fig. 5 case is an extremum
of its roll's gain curve: a peak where the rigid gain exceeds that of its neighbouring cases
in rate, a valley where it is below; its ``k`` is the integer nearest
``sqrt(3) n l_max / (pi rate)`` of the kind's parity (at gamma0 = 0 the peaks are at even k,
the valleys at odd k: ``fig5_extrema.csv``), so that a roll's extremum, shifted to a lower
rate, keeps its k.
"""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib as mpl
import numpy as np
import pandas as pd

import tetherlift as tl

from . import style
from ._io import NOT_BUILT, ReportFiles, read_summary, save_figure, section_head, write_summary
from .analysis import second_order_term_km
from .claims import claim
from .data import ReportData, mean_motion, metrics_path, system_of

STUDY = "fidelity"
ARTEFACT = "fidelity.png"
SUMMARY = "fidelity_summary.json"
OPTIONAL = True
CAPTION = (
    "The rigid tether's conclusions against an elastic, flexible one (not in the paper): "
    "(a) the flexible minus the rigid gain at Fig. 5's peak and valley rates; (b) the error of "
    "the 7 + 4δ rule, γ0 = 0; (c) the initial roll's effect, the gain at γ0 = 30° minus that "
    "at 0° for each k; (d) how long the elastic tether is slack; (e) the greatest segment "
    "tension beside the rigid tether's greatest tension; (f) Table 1's orbits deployed at "
    "10 m/s: the flexible gain from perigee relative to the rigid one (open: twice the beads)."
)
#: An elastic tether keeps a gain of Fig. 5 when it moves it by at most this share of the
#: rigid curve's swing there (the least rigid gain difference to a neighbouring extremum).
SWING_TOL = 0.1
#: The 7 + 4 delta rule's error criterion (as fig5.rule_7_plus_4delta): the numerical gain
#: minus the rule is the second-order term of Eq. (26) within this share.
RULE_RATIO_TOL = 0.2
#: The roll's effect (gain at the larger roll minus that at gamma0 = 0, per k) is kept when
#: it has the rigid effect's sign and is within this share of it.
ROLL_TOL = 0.25
#: A bead count is converged where twice the beads move the gain by at most this (relative).
BEAD_TOL = 1e-3

CASE_COLUMNS = [
    "system.orbiter_mass_kg", "system.payload_mass_kg", "system.tether_mass_kg",
    "system.initial_length_m", "system.max_length_km", "orbit.perigee_radius_km",
    "orbit.eccentricity", "deployment.rate_mps", "initial.roll_deg",
]  # fmt: skip
#: The metrics columns this section reads.
COLUMNS = [
    *CASE_COLUMNS, "status", "integrator.engine", "integrator.EA_N", "integrator.beads",
    "apogee_gain_km", "apogee_gain_from_perigee_km", "delta", "r2_km", "rule_7_4delta_km",
    "taut", "tension_max_N", "strain_max", "segment_tension_max_N", "slack_episodes",
    "slack_time_s",
]  # fmt: skip
_PER_RUN = [
    "apogee_gain_km", "apogee_gain_from_perigee_km", "delta", "r2_km", "rule_7_4delta_km",
    "taut", "tension_max_N", "strain_max", "segment_tension_max_N", "slack_episodes",
    "slack_time_s",
]  # fmt: skip


def _ea_key(ea: float) -> str:
    """``1e+06`` for EA = 1e6 N: the key of a stiffness in the summary and claim ids."""
    return f"{ea:.0e}"


#: Table 1's system and perigee radius (conf/system/elliptic_paper.yaml and
#: conf/orbit/elliptic_paper.yaml; tests/pipeline/studies/test_fidelity.py checks that they agree):
#: the report tells the study's Table 1 orbits from its Fig. 5 cases by them, reading the store only
#: (it never composes a config).
TABLE1_CASE = {
    "system.orbiter_mass_kg": 100_000.0,
    "system.payload_mass_kg": 500.0,
    "system.tether_mass_kg": 500.0,
    "system.initial_length_m": 10.0,
    "system.max_length_km": 100.0,
    "orbit.perigee_radius_km": 6818.0,
}


def _table1_case() -> dict:
    """Table 1's system and perigee radius (:data:`TABLE1_CASE`)."""
    return dict(TABLE1_CASE)


def _runs(data: ReportData) -> pd.DataFrame | None:
    """The released runs with ``case`` (an id per case), ``group`` (``fig5`` | ``orbits``)
    and ``EA`` (NaN for the rigid engine)."""
    df = data.metrics(STUDY, COLUMNS)
    if df is None:
        return None
    df = df[df["status"] == tl.RELEASED].copy()
    if df.empty:
        return None
    df["flexible"] = df["integrator.engine"] == "flexible"
    df["EA"] = np.where(df["flexible"], df["integrator.EA_N"].astype(float), math.nan)
    df["case"] = df[CASE_COLUMNS].round(9).astype(str).agg("|".join, axis=1)
    table1 = _table1_case()
    is_table1 = np.ones(len(df), dtype=bool)
    for column, value in table1.items():
        is_table1 &= np.isclose(df[column].to_numpy(float), float(value))
    df["group"] = np.where(is_table1, "orbits", "fig5")
    return df


def measure(data: ReportData) -> dict | None:
    """Every pairing and measurement of the section; computed once per build."""
    return data.memo((STUDY, "measure"), lambda: _measure(data))


def _values(row) -> dict:
    return {c: (None if pd.isna(row[c]) else float(row[c])) for c in _PER_RUN}


def _measure(data: ReportData) -> dict | None:
    df = _runs(data)
    if df is None:
        return None
    flexible = df[df["flexible"]]
    if flexible.empty or not (~df["flexible"]).any():
        return None
    beads = int(flexible["integrator.beads"].mode().iloc[0])
    main = flexible[flexible["integrator.beads"] == beads]
    stiffnesses = sorted(float(ea) for ea in main["EA"].unique())
    rigid = df[~df["flexible"]].drop_duplicates("case").set_index("case")
    cases = []
    for case, row in rigid.iterrows():
        entry = {
            "group": row["group"],
            "eccentricity": float(row["orbit.eccentricity"]),
            "rate_mps": float(row["deployment.rate_mps"]),
            "roll_deg": float(row["initial.roll_deg"]),
            "perigee_radius_km": float(row["orbit.perigee_radius_km"]),
            "bounce_per_static": {},
            "rigid": _values(row),
            "flexible": {},
        }
        system, n = system_of(row), mean_motion(row)
        for ea in stiffnesses:
            entry["bounce_per_static"][_ea_key(ea)] = _bounce_per_static(
                system, n, entry["rate_mps"], ea
            )
            hit = main[(main["case"] == case) & (main["EA"] == ea)]
            if len(hit):
                entry["flexible"][_ea_key(ea)] = _values(hit.iloc[0])
        cases.append(entry)
    _label_extrema(cases, rigid)
    bead_check = []
    for _, row in flexible[flexible["integrator.beads"] != beads].iterrows():
        ref = main[(main["case"] == row["case"]) & (main["EA"] == row["EA"])]
        if ref.empty:
            continue
        coarse, fine = float(ref.iloc[0]["apogee_gain_km"]), float(row["apogee_gain_km"])
        bead_check.append({
            "group": row["group"], "eccentricity": float(row["orbit.eccentricity"]),
            "rate_mps": float(row["deployment.rate_mps"]),
            "roll_deg": float(row["initial.roll_deg"]), "EA_N": float(row["EA"]),
            "beads": int(row["integrator.beads"]), "gain_km": fine, "gain_at_study_beads_km":
            coarse, "relative_change": abs(fine - coarse) / abs(coarse),
            "converged": abs(fine - coarse) <= BEAD_TOL * abs(coarse),
        })  # fmt: skip
    return {
        "beads": beads,
        "stiffnesses_N": stiffnesses,
        "runs": len(data.metrics(STUDY, ["status"])),
        "released": len(df),
        "cases": cases,
        "bead_check": bead_check,
        "sizing": _sizing(cases, stiffnesses),
    }


def _bounce_per_static(system: tl.TetherSystem, n: float, rate_mps: float, ea: float) -> float:
    """The tension of the axial bounce after a uniform reel stops at ``rate_mps``,
    ``rate sqrt(EA m_r / l)``, over the static tension on the local vertical, ``3 n^2 l m_r``
    (docs/flexible.md, "What the schemes ask of a tether"): above 1 the bounce slackens it."""
    m1, m2, mt = system.orbiter_mass_kg, system.payload_mass_kg, system.tether_mass_kg
    m_r = (m1 + mt / 2) * (m2 + mt / 2) / system.total_mass_kg
    length = system.max_length_m
    return rate_mps * math.sqrt(ea * m_r / length) / (3 * n * n * length * m_r)


def _label_extrema(cases: list[dict], rigid: pd.DataFrame) -> None:
    """``kind`` (peak | valley) and ``k`` of each Fig. 5 case, from the rigid gains of its
    roll's cases (module docstring)."""
    first = rigid[rigid["group"] == "fig5"]
    if first.empty:
        return
    row = first.iloc[0]
    rate_1 = float(tl.uniform_extremum_rates_mps(mean_motion(row), system_of(row).max_length_m, 1))
    for roll in sorted({c["roll_deg"] for c in cases if c["group"] == "fig5"}):
        curve = sorted(
            (c for c in cases if c["group"] == "fig5" and c["roll_deg"] == roll),
            key=lambda c: c["rate_mps"],
        )
        gains = [c["rigid"]["apogee_gain_km"] for c in curve]
        for i, c in enumerate(curve):
            neighbours = [gains[j] for j in (i - 1, i + 1) if 0 <= j < len(curve)]
            kind = None
            if neighbours and all(gains[i] > g for g in neighbours):
                kind = "peak"
            elif neighbours and all(gains[i] < g for g in neighbours):
                kind = "valley"
            x = rate_1 / c["rate_mps"]
            if kind is None:
                k = max(1, round(x))
            else:  # the nearest integer of the kind's parity (peaks even)
                odd = kind == "valley"
                k = max(1, 2 * round((x - odd) / 2) + odd)
            c["kind"], c["k"] = kind, int(k)
            c["swing_km"] = min(abs(gains[i] - g) for g in neighbours) if neighbours else None


def _sizing(cases: list[dict], stiffnesses: list[float]) -> dict:
    """Per stiffness: the greatest strain and segment tension over every case (and which),
    the rigid tether's greatest tension, the slack runs."""
    out = {}
    rigid_max = max((c["rigid"]["tension_max_N"] or 0.0) for c in cases)
    for ea in stiffnesses:
        key = _ea_key(ea)
        have = [c for c in cases if key in c["flexible"]]
        if not have:
            continue

        def worst(column, have=have, key=key):
            c = max(have, key=lambda c: c["flexible"][key][column] or -math.inf)
            return c["flexible"][key][column], _case_label(c)

        strain, strain_at = worst("strain_max")
        tension, tension_at = worst("segment_tension_max_N")
        slack = [c for c in have if c["flexible"][key]["taut"] == 0.0]
        out[key] = {
            "EA_N": ea,
            "cases": len(have),
            "strain_max": strain,
            "strain_max_case": strain_at,
            "segment_tension_max_N": tension,
            "segment_tension_max_case": tension_at,
            "rigid_tension_max_N": rigid_max,
            "slack_cases": len(slack),
            "slack_cases_rigid_taut": sum(c["rigid"]["taut"] == 1.0 for c in slack),
            "slack_time_max_s": max((c["flexible"][key]["slack_time_s"] or 0.0) for c in have),
        }
    return out


def _case_label(c: dict) -> str:
    if c["group"] == "orbits":
        return f"Table 1 e = {c['eccentricity']:g}"
    kind = f"k = {c.get('k')} {c.get('kind') or 'case'}"
    return f"{kind}, γ0 = {c['roll_deg']:g}°, {c['rate_mps']:g} m/s"


# --- the claims ------------------------------------------------------------------------------


def _fig5(m: dict) -> list[dict]:
    return [c for c in m["cases"] if c["group"] == "fig5"]


def _extrema_claim(m: dict, key: str) -> dict | None:
    rows = [c for c in _fig5(m) if key in c["flexible"] and c.get("swing_km")]
    if not rows:
        return None
    shifts = {}
    worst = 0.0
    for c in rows:
        shift = c["flexible"][key]["apogee_gain_km"] - c["rigid"]["apogee_gain_km"]
        share = abs(shift) / c["swing_km"]
        worst = max(worst, share)
        shifts[f"k{c['k']}_{c['kind']}_roll_{c['roll_deg']:g}deg"] = {
            "gain_shift_km": shift, "swing_km": c["swing_km"], "shift_over_swing": share,
        }  # fmt: skip
    order = _order_kept(m, key)
    ok = worst <= SWING_TOL and order
    return claim(
        f"fidelity.extrema_gains.EA={key}",
        f"Fig. 5's peaks and valleys (the gains at the rates √3 n lmax/πk, k = 3–8) hold for an "
        f"elastic tether of EA = {float(key):.0e} N",
        {"max_shift_over_swing": worst, "peaks_above_valleys": order, "cases": shifts},
        f"at every peak and valley rate the flexible gain is the rigid one within "
        f"{SWING_TOL:.0%} of the rigid curve's swing there (the least gain difference to a "
        "neighbouring extremum), and every peak's flexible gain exceeds its neighbouring "
        "valleys'",
        ok,
        f"shift {min(v['gain_shift_km'] for v in shifts.values()):+.1f} to "
        f"{max(v['gain_shift_km'] for v in shifts.values()):+.1f} km, at most {worst:.2f} of the "
        f"swing; peaks above their valleys: {'yes' if order else 'no'}.",
        ARTEFACT,
    )


def _order_kept(m: dict, key: str) -> bool:
    """Every peak's flexible gain above its neighbouring valleys' (same roll)."""
    for roll in {c["roll_deg"] for c in _fig5(m)}:
        curve = sorted((c for c in _fig5(m) if c["roll_deg"] == roll and key in c["flexible"]),
                       key=lambda c: c["rate_mps"])  # fmt: skip
        gains = [c["flexible"][key]["apogee_gain_km"] for c in curve]
        for i, c in enumerate(curve):
            for j in (i - 1, i + 1):
                if 0 <= j < len(curve) and c.get("kind") == "peak" and gains[i] <= gains[j]:
                    return False
    return True


def _rule_claim(m: dict, key: str) -> dict | None:
    rows = [c for c in _fig5(m) if c["roll_deg"] == 0.0 and key in c["flexible"]]
    if not rows:
        return None
    ratios, errors, rigid_errors = [], [], []
    for c in rows:
        f = c["flexible"][key]
        R = c["perigee_radius_km"]  # the circular orbit's radius, the rule's R
        ratios.append((f["apogee_gain_km"] - f["rule_7_4delta_km"])
                      / float(second_order_term_km(R, f["r2_km"], f["delta"])))  # fmt: skip
        errors.append((f["apogee_gain_km"] - f["rule_7_4delta_km"]) / f["r2_km"])
        r = c["rigid"]
        rigid_errors.append((r["apogee_gain_km"] - r["rule_7_4delta_km"]) / r["r2_km"])
    ratios = np.array(ratios)
    ok = bool(np.all(np.abs(ratios - 1) <= RULE_RATIO_TOL))
    return claim(
        f"fidelity.rule_7_plus_4delta.EA={key}",
        f"ΔRa2 = (7 + 4δ) r2 (29) to first order in r2/R, for an elastic tether of "
        f"EA = {float(key):.0e} N (δ and r2 those of the orbiter-payload chord at the release)",
        {
            "runs": len(rows),
            "error_over_second_order_term": {"min": ratios.min(), "max": ratios.max()},
            "rule_error_over_r2": {"min": min(errors), "max": max(errors)},
            "rigid_rule_error_over_r2": {"min": min(rigid_errors), "max": max(rigid_errors)},
        },
        f"as fig5.rule_7_plus_4delta: for every γ0 = 0 run the numerical gain minus (7 + 4δ) r2 "
        f"equals (30 + 36δ + 10δ²) r̂² R within {RULE_RATIO_TOL:.0%}",
        ok,
        f"{len(rows)} runs: the rule's error is {ratios.min():.3f}–{ratios.max():.3f} × the "
        f"second-order term ({min(errors):.3f}–{max(errors):.3f} r2; rigid "
        f"{min(rigid_errors):.3f}–{max(rigid_errors):.3f} r2).",
        ARTEFACT,
    )


def _roll_effects(m: dict, key: str | None) -> dict[str, float]:
    """``{"k3_valley_roll_30deg": gain(roll) - gain(0)}`` per k, rigid (``key`` None) or
    flexible at stiffness ``key``."""
    out = {}
    at_zero = {(c["k"], c["kind"]): c for c in _fig5(m) if c["roll_deg"] == 0.0}
    for c in _fig5(m):
        base = at_zero.get((c["k"], c["kind"]))
        if c["roll_deg"] == 0.0 or base is None or c.get("kind") is None:
            continue
        if key is None:
            gain, gain0 = c["rigid"]["apogee_gain_km"], base["rigid"]["apogee_gain_km"]
        elif key in c["flexible"] and key in base["flexible"]:
            gain = c["flexible"][key]["apogee_gain_km"]
            gain0 = base["flexible"][key]["apogee_gain_km"]
        else:
            continue
        out[f"k{c['k']}_{c['kind']}_roll_{c['roll_deg']:g}deg"] = gain - gain0
    return out


def _roll_claim(m: dict, key: str) -> dict | None:
    rigid, elastic = _roll_effects(m, None), _roll_effects(m, key)
    common = [k for k in rigid if k in elastic]
    if not common:
        return None
    worst = max(abs(elastic[k] - rigid[k]) / abs(rigid[k]) for k in common)
    same_sign = all(np.sign(elastic[k]) == np.sign(rigid[k]) for k in common)
    ok = same_sign and worst <= ROLL_TOL
    return claim(
        f"fidelity.roll_effect.EA={key}",
        f"The initial roll's effect on Fig. 5's peaks and valleys (rigid: the gain at γ0 = 30° "
        f"minus that at 0°, per k) holds for an elastic tether of EA = {float(key):.0e} N",
        {
            "max_relative_change": worst,
            "same_sign": same_sign,
            "rigid_km": {k: rigid[k] for k in common},
            "flexible_km": {k: elastic[k] for k in common},
        },
        f"for every k the flexible effect has the rigid one's sign and is within {ROLL_TOL:.0%} "
        "of it (each roll's extremum at its own rate, paired by k)",
        ok,
        "; ".join(f"{k.split('_roll')[0]}: {rigid[k]:+.1f} → {elastic[k]:+.1f} km" for k in common),
        ARTEFACT,
    )


def _slack_claim(m: dict, key: str) -> dict | None:
    rows = [c for c in m["cases"] if key in c["flexible"]]
    if not rows:
        return None
    agree = [c for c in rows if (c["flexible"][key]["taut"] == 0.0) == (c["rigid"]["taut"] == 0.0)]
    slack = [c for c in rows if c["flexible"][key]["taut"] == 0.0]
    bounce = [c for c in rows if (c["bounce_per_static"][key] > 1) == (c in slack)]
    missed = [_case_label(c) for c in slack if c["rigid"]["taut"] == 1.0]
    return claim(
        f"fidelity.taut_predicts_slack.EA={key}",
        f"The rigid model's `taut` flag (its tension never negative) predicts where an elastic "
        f"tether of EA = {float(key):.0e} N goes slack (the paper's assumption: the tether "
        "stays taut and straight)",
        {
            "cases": len(rows),
            "slack_cases": len(slack),
            "agreeing_cases": len(agree),
            "slack_where_rigid_taut": len(missed),
            "bounce_criterion_agreeing_cases": len(bounce),
        },
        "every case's flexible run is slack at some time exactly where its rigid run is not taut",
        len(agree) == len(rows),
        f"{len(slack)} of {len(rows)} cases go slack, {len(missed)} of them where the rigid "
        f"run is taut; the reel-stop bounce criterion (bounce tension over static tension > 1) "
        f"agrees in {len(bounce)} of {len(rows)}.",
        ARTEFACT,
    )


def _table1_claim(m: dict, key: str) -> dict | None:
    rows = sorted((c for c in m["cases"] if c["group"] == "orbits" and key in c["flexible"]),
                  key=lambda c: c["eccentricity"])  # fmt: skip
    if len(rows) < 2:
        return None
    gains = [c["flexible"][key]["apogee_gain_from_perigee_km"] for c in rows]
    rigid = [c["rigid"]["apogee_gain_from_perigee_km"] for c in rows]
    ok = bool(np.all(np.diff(gains) > 0))
    return claim(
        f"fidelity.gain_increases_with_e.EA={key}",
        "It may be noted that a larger altitude gain can result for higher eccentricity "
        f"(Table 1's orbits deployed from perigee, an elastic tether of EA = {float(key):.0e} N)",
        {
            "eccentricity": [c["eccentricity"] for c in rows],
            "gain_from_perigee_km": gains,
            "rigid_gain_from_perigee_km": rigid,
        },
        "the flexible gain from perigee strictly increases with e over the study's orbits",
        ok,
        "; ".join(
            f"e = {c['eccentricity']:g}: {g:,.0f} km (rigid {r:,.0f})"
            for c, g, r in zip(rows, gains, rigid, strict=True)
        ),
        ARTEFACT,
    )


def claims(data: ReportData) -> list[dict]:
    m = measure(data)
    if m is None:
        return []
    out = []
    for make in (_extrema_claim, _rule_claim, _roll_claim, _slack_claim, _table1_claim):
        for ea in m["stiffnesses_N"]:
            made = make(m, _ea_key(ea))
            if made is not None:
                out.append(made)
    return out


# --- the figure and the summary --------------------------------------------------------------


def summarize(data: ReportData) -> dict | None:
    m = measure(data)
    if m is None:
        return None
    return {**m, "verdicts": {c["id"]: c["verdict"] for c in claims(data)}}


def render(data: ReportData, out: ReportFiles) -> list[Path]:
    summary = summarize(data)
    if summary is None:
        return []
    paths = [write_summary(out, SUMMARY, summary, digits=8)]
    m = measure(data)
    keys = [_ea_key(ea) for ea in m["stiffnesses_N"]]
    colours = dict(zip(keys, style.colors(len(keys)), strict=True))
    fig5 = _fig5(m)
    rate_label = r"deployment rate $\dot\ell_t$, m/s"
    with style.journal_style():
        fig, axes = style.new_figure(style.TWO_COLUMN_IN, 5.2, ncols=3, nrows=2)
        (ax, bx, cx), (dx, ex, fx) = axes
        for key in keys:
            colour = colours[key]
            label = f"EA = {float(key):.0e} N"
            for roll in sorted({c["roll_deg"] for c in fig5}):
                marker = "o" if roll == 0.0 else "s"
                rows = [c for c in fig5 if key in c["flexible"] and c["roll_deg"] == roll]
                x = [c["rate_mps"] for c in rows]
                fill = colour if roll == 0.0 else "none"
                shift = [
                    c["flexible"][key]["apogee_gain_km"] - c["rigid"]["apogee_gain_km"]
                    for c in rows
                ]
                ax.plot(
                    x,
                    shift,
                    marker,
                    color=colour,
                    mfc=fill,
                    ms=3.5,
                    label=label if roll == 0.0 else None,
                )
                slack = [c["flexible"][key]["slack_time_s"] for c in rows]
                dx.plot(x, slack, marker, color=colour, mfc=fill, ms=3.5)
                tension = [c["flexible"][key]["segment_tension_max_N"] / 1e3 for c in rows]
                ex.plot(x, tension, marker, color=colour, mfc=fill, ms=3.5)
            flat = sorted(
                (c for c in fig5 if c["roll_deg"] == 0.0 and key in c["flexible"]),
                key=lambda c: c["rate_mps"],
            )
            bx.plot(
                [c["rate_mps"] for c in flat],
                [_rule_error(c["flexible"][key]) for c in flat],
                "o-",
                color=colour,
                ms=3,
                lw=0.6,
            )
            effects = _roll_effects(m, key)
            cx.plot([_k_of(k) for k in effects], list(effects.values()), "o", color=colour, ms=3.5)
            orbits = sorted(
                (c for c in m["cases"] if c["group"] == "orbits" and key in c["flexible"]),
                key=lambda c: c["eccentricity"],
            )
            fx.plot(
                [c["eccentricity"] for c in orbits],
                [100 * _relative(c["flexible"][key], c["rigid"]) for c in orbits],
                "o-",
                color=colour,
                ms=3,
                lw=0.6,
            )
            for check in m["bead_check"]:
                if _ea_key(check["EA_N"]) == key and check["group"] == "orbits":
                    rigid = next(
                        c["rigid"] for c in orbits if c["eccentricity"] == check["eccentricity"]
                    )
                    fx.plot(
                        check["eccentricity"],
                        100
                        * (check["gain_km"] - rigid["apogee_gain_km"])
                        / rigid["apogee_gain_km"],
                        "o",
                        mfc="none",
                        color=colour,
                        ms=4.5,
                    )
        ax.axhline(0.0, color="0.5", lw=0.6)
        ax.set_yscale("symlog", linthresh=1.0)
        ax.plot([], [], "s", color="0.4", mfc="none", label="open: γ0 ≠ 0")
        ax.legend(loc="center right", fontsize=5.5)
        ax.set_xlabel(rate_label)
        ax.set_ylabel("flexible − rigid gain, km")
        ax.set_title("(a) Fig. 5's peaks and valleys")
        flat = sorted((c for c in fig5 if c["roll_deg"] == 0.0), key=lambda c: c["rate_mps"])
        bx.plot(
            [c["rate_mps"] for c in flat],
            [_rule_error(c["rigid"]) for c in flat],
            "k--",
            lw=0.8,
            label="rigid",
        )
        bx.legend(loc="lower right", fontsize=5.5)
        bx.set_xlabel(rate_label)
        bx.set_ylabel(r"(gain $-\ (7 + 4\delta)\,r_2$) / $r_2$")
        bx.set_title(r"(b) the $7 + 4\delta$ rule's error, $\gamma_0$ = 0")
        rigid_effects = _roll_effects(m, None)
        cx.plot(
            [_k_of(k) for k in rigid_effects],
            list(rigid_effects.values()),
            "kx",
            ms=4,
            label="rigid",
        )
        cx.legend(loc="upper right", fontsize=5.5)
        cx.set_xlabel("k")
        cx.set_ylabel(r"gain at $\gamma_0$ = 30° − at 0°, km")
        cx.set_title("(c) the initial roll's effect")
        dx.set_xlabel(rate_label)
        dx.set_ylabel("time slack, s")
        dx.set_title("(d) the elastic tether slack")
        ex.plot(
            [c["rate_mps"] for c in fig5],
            [c["rigid"]["tension_max_N"] / 1e3 for c in fig5],
            "kx",
            ms=4,
            label="rigid: greatest tension",
        )
        ex.set_yscale("log")
        ex.yaxis.set_major_locator(mpl.ticker.LogLocator(base=10.0, subs=(1.0, 2.0, 5.0)))
        ex.yaxis.set_major_formatter(mpl.ticker.ScalarFormatter())
        ex.yaxis.set_minor_formatter(mpl.ticker.NullFormatter())
        ex.legend(loc="upper left", fontsize=5.5)
        ex.set_xlabel(rate_label)
        ex.set_ylabel("greatest segment tension, kN")
        ex.set_title("(e) the tension to size for")
        fx.axhline(0.0, color="0.5", lw=0.6)
        fx.set_yscale("symlog", linthresh=1.0)
        fx.set_xlabel("eccentricity e")
        fx.set_ylabel("flexible / rigid gain from perigee − 1, %")
        fx.set_title("(f) Table 1's orbits, 10 m/s")
        paths += save_figure(fig, out, STUDY)
    return paths


def _rule_error(v: dict) -> float:
    return (v["apogee_gain_km"] - v["rule_7_4delta_km"]) / v["r2_km"]


def _relative(v: dict, rigid: dict) -> float:
    column = "apogee_gain_from_perigee_km"
    return (v[column] - rigid[column]) / rigid[column]


def _k_of(name: str) -> int:
    return int(name.split("_")[0][1:])


# --- index.md --------------------------------------------------------------------------------


def index_lines(data: ReportData, out: ReportFiles) -> list[str]:
    s = read_summary(out, SUMMARY)
    if s is None:
        return list(NOT_BUILT)
    title = (
        "**The rigid tether's conclusions against an elastic one** — guide: `docs/flexible.md`, "
        '"The fidelity study".'
    )
    lines = section_head(out, title, "Fidelity", ARTEFACT, SUMMARY, CAPTION)
    keys = [_ea_key(ea) for ea in s["stiffnesses_N"]]
    eas = " / ".join(f"{float(k):.0e}" for k in keys)
    lines += [
        f"Data: `{metrics_path(data.data_dir, STUDY)}` — {s['runs']} runs ({s['released']} "
        f"released): each case with the rigid engine and the flexible one at {s['beads']} "
        f"beads for EA = {eas} N.",
        "",
        "**Fig. 5's peaks and valleys** (flexible − rigid gain, km; time slack, s):",
        "",
        "| γ0 | k | kind | rate, m/s | rigid gain, km | "
        + " | ".join(f"Δ gain {float(k):.0e}" for k in keys)
        + " | "
        + " | ".join(f"slack s {float(k):.0e}" for k in keys)
        + " |",
        "|---:|---:|---|---:|---:|" + "---:|" * (2 * len(keys)),
    ]
    for c in sorted((c for c in s["cases"] if c["group"] == "fig5"),
                    key=lambda c: (c["roll_deg"], c.get("k") or 0)):  # fmt: skip
        cells = [f"{c['roll_deg']:g}°", str(c.get("k")), c.get("kind") or "—",
                 f"{c['rate_mps']:g}", f"{c['rigid']['apogee_gain_km']:.1f}"]  # fmt: skip
        for k in keys:
            f = c["flexible"].get(k)
            cells.append("—" if f is None else
                         f"{f['apogee_gain_km'] - c['rigid']['apogee_gain_km']:+.1f}")  # fmt: skip
        for k in keys:
            f = c["flexible"].get(k)
            cells.append("—" if f is None else f"{f['slack_time_s']:,.0f}")
        lines.append("| " + " | ".join(cells) + " |")
    orbits = sorted((c for c in s["cases"] if c["group"] == "orbits"),
                    key=lambda c: c["eccentricity"])  # fmt: skip
    if orbits:
        lines += [
            "",
            "**Table 1's orbits** deployed uniformly from perigee (gain from perigee, km; the "
            "rigid run's `taut`; time slack, s):",
            "",
            "| e | rigid gain, km | rigid taut | "
            + " | ".join(f"gain {float(k):.0e}" for k in keys)
            + " | "
            + " | ".join(f"slack s {float(k):.0e}" for k in keys)
            + " |",
            "|---:|---:|---|" + "---:|" * (2 * len(keys)),
        ]
        for c in orbits:
            cells = [f"{c['eccentricity']:g}", f"{c['rigid']['apogee_gain_from_perigee_km']:,.0f}",
                     "yes" if c["rigid"]["taut"] == 1.0 else "**no**"]  # fmt: skip
            for k in keys:
                f = c["flexible"].get(k)
                cells.append("—" if f is None else f"{f['apogee_gain_from_perigee_km']:,.0f}")
            for k in keys:
                f = c["flexible"].get(k)
                cells.append("—" if f is None else f"{f['slack_time_s']:,.0f}")
            lines.append("| " + " | ".join(cells) + " |")
    lines += [
        "",
        "**What to size the tether for** (over every case):",
        "",
        "| EA, N | greatest strain | where | greatest segment tension, kN | where | rigid "
        "greatest tension, kN | cases slack | of them rigid taut | longest slack, s |",
        "|---:|---:|---|---:|---|---:|---:|---:|---:|",
    ]
    for k in keys:
        z = s["sizing"].get(k)
        if z is None:
            continue
        lines.append(
            f"| {float(k):.0e} | {z['strain_max']:.2%} | {z['strain_max_case']} | "
            f"{z['segment_tension_max_N'] / 1e3:.1f} | {z['segment_tension_max_case']} | "
            f"{z['rigid_tension_max_N'] / 1e3:.1f} | {z['slack_cases']} of {z['cases']} | "
            f"{z['slack_cases_rigid_taut']} | {z['slack_time_max_s']:,.0f} |"
        )
    if s["bead_check"]:
        lines += [
            "",
            f"**The bead count** ({s['beads']} beads) against twice the beads (converged: the "
            f"gain moves by at most {BEAD_TOL:g}, relative):",
            "",
            "| case | EA, N | gain, km | at twice the beads, km | relative change | converged |",
            "|---|---:|---:|---:|---:|---|",
        ]
        for b in s["bead_check"]:
            where = (f"Table 1 e = {b['eccentricity']:g}" if b["group"] == "orbits" else
                     f"γ0 = {b['roll_deg']:g}°, {b['rate_mps']:g} m/s")  # fmt: skip
            lines.append(
                f"| {where} | {b['EA_N']:.0e} | {b['gain_at_study_beads_km']:,.1f} | "
                f"{b['gain_km']:,.1f} | {b['relative_change']:.1e} | "
                f"{'yes' if b['converged'] else '**no**'} |"
            )
    return [*lines, ""]
