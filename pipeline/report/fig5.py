"""Fig. 5: apogee gain vs uniform deployment rate; extrema at 53.4/k; the 7 + 4 delta rule."""

from __future__ import annotations

import io
import math
from pathlib import Path

import numpy as np
import pandas as pd

import tetherlift as tl

from . import style
from ._io import ReportFiles, save_figure
from .analysis import (
    Extremum,
    local_extrema,
    nearest_extremum,
    scaling_exponent,
    second_order_term_km,
)
from .claims import claim
from .data import SYSTEM_COLUMNS, ReportData, mean_motion, most_common_row, released

STUDY = "fig5"
ARTEFACT = "fig5.png"
CAPTION = (
    "Fig. 5 Typical variation of gain in apogee altitude as influenced by the uniform "
    "deployment rate."
)
EXTREMUM_K = range(3, 9)
EXTREMUM_TOL_MPS = 0.5
RULE_RATIO_TOL = 0.2
SCALING_TOL = 0.1
EQ26_RATIO_TOL = 0.1


#: The columns the figure and its claims read (a million-row table is narrowed to them
#: before it is grouped and sorted).
CURVE_COLUMNS = [
    "status",
    "initial.roll_deg",
    "deployment.rate_mps",
    "apogee_gain_km",
    "rule_7_4delta_km",
    "eq26_apogee_gain_km",
    "r2_km",
    "delta",
    "orbit.perigee_radius_km",
]
#: Every column of the table this module reads.
COLUMNS = [
    *CURVE_COLUMNS,
    *SYSTEM_COLUMNS,
    "deployment.scheme",
    "initial.roll_rate",
    "taut",
]


def measure(data: ReportData) -> dict | None:
    """The curves (per initial roll, sorted by rate), their extrema and the k marks; computed
    once per build."""
    return data.memo((STUDY, "measure"), lambda: _measure(data))


def _measure(data: ReportData) -> dict | None:
    full = data.metrics(STUDY, COLUMNS)
    if full is None:
        return None
    uniform = (full["deployment.scheme"] == "uniform").to_numpy()
    if not uniform.any():
        return None
    ref = most_common_row(full[uniform] if not uniform.all() else full, SYSTEM_COLUMNS)
    n = mean_motion(ref)
    lmax_m = float(ref["system.max_length_km"]) * 1e3
    # One stable sort by (roll, rate) and one copy; each curve is then a slice of it.
    roll_deg = full["initial.roll_deg"].to_numpy(float)
    rate_mps = full["deployment.rate_mps"].to_numpy(float)
    rows = np.flatnonzero(uniform & ~np.isnan(roll_deg))
    if rows.size == 0:
        return None
    rows = rows[np.lexsort((rate_mps[rows], roll_deg[rows]))]
    df = full[[c for c in CURVE_COLUMNS if c in full.columns]].take(rows)
    sorted_rolls = roll_deg[rows]
    starts = np.flatnonzero(np.r_[True, sorted_rolls[1:] != sorted_rolls[:-1]])
    curves = {}
    for start, stop in zip(starts, [*starts[1:], rows.size], strict=True):
        group = df.iloc[start:stop]
        rel = released(group)
        curves[float(sorted_rolls[start])] = {
            "all": group,
            "rel": rel,
            "extrema": local_extrema(rel["deployment.rate_mps"], rel["apogee_gain_km"]),
        }
    rates = np.unique(rate_mps[rows])
    step = float(np.median(np.diff(rates))) if rates.size > 1 else 1.0
    marks = []
    # k marks while they are two samples apart and, on a fine sweep, half a percent of the
    # range apart (a million-run sweep would otherwise draw fifty lines into 1-3 m/s)
    closest = max(2.0 * step, 0.005 * float(rates.max() - rates.min()))
    k = 1
    while True:
        rk = float(tl.uniform_extremum_rates_mps(n, lmax_m, k))
        spacing = rk - float(tl.uniform_extremum_rates_mps(n, lmax_m, k + 1))
        if rk < rates.min() or spacing < closest:
            break
        if rk <= rates.max():
            marks.append((k, rk))
        k += 1
    return {"curves": curves, "n": n, "lmax_m": lmax_m, "marks": marks, "rates": rates}


def _planar(data: ReportData) -> pd.DataFrame | None:
    df = data.metrics(STUDY, COLUMNS)
    if df is None:
        return None
    zero = pd.Series(0.0, index=df.index)
    roll_rate = df.get("initial.roll_rate", zero).fillna(0.0)
    ecc = df.get("orbit.eccentricity", zero).fillna(0.0)
    planar = (
        (df["status"] == tl.RELEASED)
        & (df["initial.roll_deg"] == 0)
        & (roll_rate == 0)
        & (ecc == 0)
    )
    columns = [c for c in CURVE_COLUMNS if c in df.columns]
    rel = df.loc[planar.to_numpy(), columns]
    return None if rel.empty else rel


def claimed_extrema(m: dict, roll: float) -> dict[int, tuple[float, Extremum | None]]:
    """``{k: (predicted rate, nearest extremum)}`` of the roll's curve, for every k of the
    claim (:data:`EXTREMUM_K`) whose rate ``sqrt(3) n lmax/(pi k)`` lies inside the sampled
    rates."""
    lo, hi = float(m["rates"].min()), float(m["rates"].max())
    out = {}
    for k in EXTREMUM_K:
        pk = float(tl.uniform_extremum_rates_mps(m["n"], m["lmax_m"], k))
        if lo < pk < hi:
            out[k] = (pk, nearest_extremum(m["curves"][roll]["extrema"], pk))
    return out


def extrema_table(m: dict) -> pd.DataFrame:
    """Every interior extremum of every curve, its nearest k, and whether the claim uses it
    (the nearest extremum to a k of :data:`EXTREMUM_K` on the gamma0 = 0 curve)."""
    used = set()
    if 0.0 in m["curves"]:
        used = {e.x for _, e in claimed_extrema(m, 0.0).values() if e is not None}
    rows = []
    for roll, curve in m["curves"].items():
        for e in curve["extrema"]:
            k = max(1, round(float(tl.uniform_extremum_rates_mps(m["n"], m["lmax_m"], 1)) / e.x))
            pk = float(tl.uniform_extremum_rates_mps(m["n"], m["lmax_m"], k))
            rows.append(
                {
                    "roll_deg": roll,
                    "kind": e.kind,
                    "rate_mps": round(e.x, 4),
                    "apogee_gain_km": round(e.y, 3),
                    "nearest_k": k,
                    "predicted_rate_mps": round(pk, 4),
                    "difference_mps": round(e.x - pk, 4),
                    "in_claim": roll == 0.0 and e.x in used,
                }
            )
    columns = [
        "roll_deg",
        "kind",
        "rate_mps",
        "apogee_gain_km",
        "nearest_k",
        "predicted_rate_mps",
        "difference_mps",
        "in_claim",
    ]
    return pd.DataFrame(rows, columns=columns)


def _zoom_window(m: dict) -> tuple[float, float] | None:
    """The rates around the claim's extrema (k = 3..8) inside the sampled range."""
    if 0.0 not in m["curves"]:
        return None
    predicted = [pk for pk, _ in claimed_extrema(m, 0.0).values()]
    if not predicted:
        return None
    lo, hi = float(m["rates"].min()), float(m["rates"].max())
    return max(lo, 0.88 * min(predicted)), min(hi, 1.1 * max(predicted))


def _label_k_marks(ax, marks: list[tuple[int, float]], span: float, everyone: bool) -> None:
    """Dotted lines at the rates sqrt(3) n lmax/(pi k), labelled with k where there is room."""
    last_label = math.inf
    for k, rk in sorted(marks, key=lambda kr: -kr[1]):  # label from the smallest k down
        ax.axvline(rk, color="0.5", ls=":", lw=0.6)
        if everyone or last_label - rk >= 0.035 * span:
            last_label = rk
            ax.text(
                rk, 1.0, f"k={k}" if (k == marks[0][0] or everyone) else f"{k}",
                transform=ax.get_xaxis_transform(), ha="center", va="bottom", fontsize=5.5,
                color="0.3",
            )  # fmt: skip


def render(data: ReportData, out: ReportFiles) -> list[Path]:
    m = measure(data)
    if m is None:
        return []
    rolls = list(m["curves"])
    colors = dict(zip(rolls, style.colors(len(rolls)), strict=True))
    planar = m["curves"].get(0.0)
    no_release = any((c["all"]["status"] != tl.RELEASED).any() for c in m["curves"].values())
    rate_label = r"uniform deployment rate $\dot\ell_t$, m/s"
    with style.journal_style():
        fig, axes = style.new_figure(style.TWO_COLUMN_IN, 5.6, ncols=2, nrows=2)
        (ax, zx), (dx, bx) = axes
        strip = None
        if no_release:
            ax, strip = style.no_release_strip(fig, ax)
        # (a) every curve over the whole range
        for i, (roll, curve) in enumerate(m["curves"].items()):
            rel = curve["rel"]
            ax.plot(
                *style.thin(rel["deployment.rate_mps"], rel["apogee_gain_km"]),
                color=colors[roll], label=rf"$\gamma_0$ = {roll:g}°",
            )  # fmt: skip
            if strip is not None:
                style.mark_no_release(
                    strip, curve["all"], "deployment.rate_mps", colors[roll], ms=3,
                    y=style.strip_row(i, rolls),
                )  # fmt: skip
        if planar is not None:
            rel = planar["rel"]
            ax.plot(
                *style.thin(rel["deployment.rate_mps"], rel["rule_7_4delta_km"]), color="0.35",
                ls="--", lw=0.7, label=r"$(7 + 4\delta)\,r_2$, $\gamma_0$ = 0",
            )  # fmt: skip
        span = float(m["rates"].max() - m["rates"].min()) or 1.0
        _label_k_marks(ax, m["marks"], span, everyone=False)
        window = _zoom_window(m)
        if window is not None:
            ax.axvspan(*window, color="0.9", lw=0, zorder=0, label="range of (b)")
        style.mark_slack(ax, data.metrics(STUDY, COLUMNS), "deployment.rate_mps", "apogee_gain_km")
        ax.set_ylabel(r"apogee gain $\Delta R_{a2} = R_{a2} - R_a$, km")
        ax.set_title(r"(a) gain vs rate; dotted: $\sqrt{3}\,n\,\ell_{max}/(\pi k)$", pad=10)
        ax.legend(loc="lower right", fontsize=5.5)
        (strip or ax).set_xlabel(rate_label)
        # (b) the claim: the gamma0 = 0 extrema against the k = 3..8 rates
        if window is not None:
            rel = planar["rel"]
            inside = rel[rel["deployment.rate_mps"].between(*window)]
            zx.plot(
                *style.thin(inside["deployment.rate_mps"], inside["apogee_gain_km"]), ".-",
                ms=2, lw=0.8,
                color=colors[0.0], label=r"$\gamma_0$ = 0°, numerical (runs)",
            )  # fmt: skip
            seen = set()
            for e in planar["extrema"]:
                if window[0] <= e.x <= window[1]:
                    label = {"max": "maximum (parabola vertex)", "min": "minimum"}[e.kind]
                    zx.plot(
                        e.x, e.y, "^" if e.kind == "max" else "v", color="C3", ms=4,
                        label=None if e.kind in seen else label,
                    )  # fmt: skip
                    seen.add(e.kind)
            claimed = [(k, pk) for k, (pk, _) in claimed_extrema(m, 0.0).items()]
            _label_k_marks(zx, claimed, span, everyone=True)
            zx.plot([], [], ":", color="0.5", lw=0.6, label=r"$\sqrt{3}\,n\,\ell_{max}/(\pi k)$")
            zx.legend(loc="lower right", fontsize=5.5)
        else:
            style.note(zx, "no k = 3-8 rate inside the sampled range on γ0 = 0")
        zx.set_xlabel(rate_label)
        zx.set_ylabel(r"apogee gain, km")
        zx.set_title(r"(b) $\gamma_0$ = 0: extrema vs the rates of k = 3-8", pad=10)
        # (c) the roll's effect, as a difference from gamma0 = 0 (the curves nearly coincide)
        if planar is not None and len(rolls) > 1:
            base = planar["rel"].set_index("deployment.rate_mps")["apogee_gain_km"]
            for roll, curve in m["curves"].items():
                if roll == 0.0:
                    continue
                gain = curve["rel"].set_index("deployment.rate_mps")["apogee_gain_km"]
                diff = (gain - base).dropna()
                dx.plot(*style.thin(diff.index, diff.to_numpy()), color=colors[roll],
                        label=rf"$\gamma_0$ = {roll:g}°")  # fmt: skip
            dx.axhline(0.0, color="0.5", lw=0.6)
            dx.legend(loc="upper right", fontsize=5.5)
        else:
            style.note(dx, "needs γ0 = 0 and another initial roll")
        dx.set_xlabel(rate_label)
        dx.set_ylabel(r"gain $-$ gain at $\gamma_0$ = 0, km")
        dx.set_title(r"(c) effect of the initial roll $\gamma_0$", pad=10)
        # (d) the 7 + 4 delta rule's error, planar
        if planar is not None:
            rel = planar["rel"]
            x = rel["deployment.rate_mps"]
            r_hat = rel["r2_km"] / rel["orbit.perigee_radius_km"]
            d = rel["delta"]
            bx.plot(
                *style.thin(x, (rel["apogee_gain_km"] - rel["rule_7_4delta_km"]) / rel["r2_km"]),
                color="C0", label="numerical − rule",
            )  # fmt: skip
            bx.plot(
                *style.thin(
                    x, (rel["eq26_apogee_gain_km"] - rel["rule_7_4delta_km"]) / rel["r2_km"]
                ),
                color="C1", ls="--", label="Eq. (26) − rule",
            )  # fmt: skip
            bx.plot(
                *style.thin(x, (30 + 36 * d + 10 * d * d) * r_hat), color="k", ls=":",
                label=r"$(30 + 36\delta + 10\delta^2)\,\hat r_2$",
            )  # fmt: skip
            bx.legend(loc="lower right", fontsize=5.5)
        else:
            style.note(bx, "no planar (γ0 = 0) runs")
        bx.set_xlabel(rate_label)
        bx.set_ylabel(r"(gain $-\ (7 + 4\delta)\,r_2$) / $r_2$")
        bx.set_title(r"(d) $\gamma_0$ = 0: error of the $7 + 4\delta$ rule", pad=10)
        paths = save_figure(fig, out, "fig5")
    buffer = io.StringIO()
    extrema_table(m).to_csv(buffer, index=False)
    paths.append(out.write_text("fig5_extrema.csv", buffer.getvalue()))
    return paths


def _extrema_claim(m: dict) -> dict | None:
    if 0.0 not in m["curves"]:
        return None
    per_k, per_roll = {}, {}
    for roll in m["curves"]:
        found = {
            k: {
                "predicted_mps": pk,
                "found_mps": None if e is None else e.x,
                "kind": None if e is None else e.kind,
                "difference_mps": math.inf if e is None else e.x - pk,
            }
            for k, (pk, e) in claimed_extrema(m, roll).items()
        }
        if roll == 0.0:
            per_k = found
        else:
            per_roll[f"roll_{roll:g}deg"] = {k: v["difference_mps"] for k, v in found.items()}
    if not per_k:
        return None
    worst = max(abs(v["difference_mps"]) for v in per_k.values())
    ok = worst <= EXTREMUM_TOL_MPS
    k_text = ", ".join(
        f"k={k}: {v['predicted_mps']:.2f}→"
        + ("none" if v["found_mps"] is None else f"{v['found_mps']:.2f} ({v['kind']})")
        for k, v in per_k.items()
    )
    return claim(
        "fig5.extrema_at_53.4_over_k",
        "it can be shown that δ is a maximum or minimum when l̇t = √3 n lmax/πk, where k is an "
        "integer. For the parameters considered here, it becomes l̇t = (54/k) m/s.",
        {
            "max_abs_difference_mps": worst,
            "roll_0deg": per_k,
            "other_rolls_difference_mps": per_roll,
        },
        f"for each k in 3..8 whose rate lies inside the sampled range, the nearest "
        f"parabola-refined extremum of the γ0 = 0 gain curve within {EXTREMUM_TOL_MPS:g} m/s",
        ok,
        f"γ0 = 0: {k_text}; worst |difference| {worst:.3f} m/s. √3 n lmax/π = "
        f"{float(tl.uniform_extremum_rates_mps(m['n'], m['lmax_m'], 1)):.2f} m/s (the paper "
        "rounds to 54).",
        ARTEFACT,
    )


def _peaks_claim(m: dict) -> dict | None:
    counts = {}
    for roll, curve in m["curves"].items():
        if len(curve["rel"]) >= 3:
            counts[f"roll_{roll:g}deg"] = {
                "maxima": sum(e.kind == "max" for e in curve["extrema"]),
                "minima": sum(e.kind == "min" for e in curve["extrema"]),
                "released_runs": len(curve["rel"]),
            }
    if not counts:
        return None
    ok = all(c["maxima"] >= 1 and c["minima"] >= 1 for c in counts.values())
    return claim(
        "fig5.peaks_and_valleys",
        "an increase in deployment rate does not necessarily lead to an increase in apogee "
        "altitude of the payload after release. Instead, the plots are characterized by the "
        "presence of peaks and valleys.",
        counts,
        "every roll curve has at least one interior maximum and one interior minimum",
        ok,
        "; ".join(f"{r}: {c['maxima']} peaks, {c['minima']} valleys" for r, c in counts.items()),
        ARTEFACT,
    )


def _rule_claims(data: ReportData) -> list[dict]:
    planar = _planar(data)
    if planar is None:
        return []
    R = planar["orbit.perigee_radius_km"].to_numpy(float)
    r2 = planar["r2_km"].to_numpy(float)
    d = planar["delta"].to_numpy(float)
    gain = planar["apogee_gain_km"].to_numpy(float)
    rule = planar["rule_7_4delta_km"].to_numpy(float)
    eq26 = planar["eq26_apogee_gain_km"].to_numpy(float)
    second = second_order_term_km(R, r2, d)
    ratio_num = (gain - rule) / second
    ratio_eq26 = (eq26 - rule) / second

    def err(r2_value):  # the rule's error against Eq. (26) at each run's R and delta
        return tl.eq26_apogee_radius_km(R, r2_value, d) - R - tl.rule_7_4delta_gain_km(r2_value, d)

    slopes = scaling_exponent(err, r2)
    r_hat = float(np.median(r2 / R))
    ok_rule = bool(
        np.all(np.abs(ratio_num - 1) <= RULE_RATIO_TOL)
        and np.all(np.abs(slopes - 2) <= SCALING_TOL)
    )
    rule_claim = claim(
        "fig5.rule_7_plus_4delta",
        "One can thus expand the right-hand side of Eqs. (26) using the binomial theorem to "
        "obtain ... ΔRa2 = Ra2 − R = (7 + 4δ) r2 (29)",
        {
            "runs": len(planar),
            "r2_over_R": r_hat,
            "rule_error_over_r2": {
                "min": float(np.min((gain - rule) / r2)),
                "max": float(np.max((gain - rule) / r2)),
            },
            "error_over_second_order_term_numerical": {
                "min": float(ratio_num.min()),
                "max": float(ratio_num.max()),
            },
            "error_over_second_order_term_eq26": {
                "min": float(ratio_eq26.min()),
                "max": float(ratio_eq26.max()),
            },
            "scaling_exponent_in_r2_over_R": {
                "min": float(slopes.min()),
                "max": float(slopes.max()),
            },
        },
        f"first order in r̂ = r2/R: for every planar released run the numerical gain minus "
        f"(7 + 4δ) r2 equals (30 + 36δ + 10δ²) r̂² R within {RULE_RATIO_TOL:.0%}, and the "
        f"rule's error against Eq. (26) at the run's δ scales as r̂^(2 ± {SCALING_TOL:g})",
        ok_rule,
        f"{len(planar)} planar runs, r̂ = {r_hat:.4f}: the rule underestimates the gain by "
        f"{np.min((gain - rule) / r2):.3f}–{np.max((gain - rule) / r2):.3f} r2; that error is "
        f"{ratio_num.min():.3f}–{ratio_num.max():.3f} × the second-order term (third-order "
        f"remainder O(r̂)); exponent {slopes.min():.3f}–{slopes.max():.3f}.",
        ARTEFACT,
    )
    closeness = np.abs(gain - eq26) / np.abs(gain - rule)
    eq26_claim = claim(
        "fig5.eq26_matches_numerical",
        "Ra2 = a2(1 + e2) = R(1 + r̂2)²[1 + r̂2(1 + δ)]² / {2 − (1 + r̂2)[1 + r̂2(1 + δ)]²} (26) "
        "(docs/model.md: Eq. 26 and the numerical release agree much better than the rule)",
        {
            "max_abs_numerical_minus_eq26_km": float(np.max(np.abs(gain - eq26))),
            "min_abs_numerical_minus_rule_km": float(np.min(np.abs(gain - rule))),
            "max_ratio": float(np.max(closeness)),
        },
        f"|numerical − Eq. 26| ≤ {EQ26_RATIO_TOL:g} × |numerical − (7 + 4δ) r2| for every planar "
        "released run",
        bool(np.all(closeness <= EQ26_RATIO_TOL)),
        f"max |numerical − Eq. 26| = {np.max(np.abs(gain - eq26)):.2f} km vs min |numerical − "
        f"rule| = {np.min(np.abs(gain - rule)):.1f} km (worst ratio {np.max(closeness):.3f}).",
        ARTEFACT,
    )
    return [rule_claim, eq26_claim]


def claims(data: ReportData) -> list[dict]:
    m = measure(data)
    if m is None:
        return []
    out = [c for c in (_extrema_claim(m), _peaks_claim(m)) if c is not None]
    return out + _rule_claims(data)
