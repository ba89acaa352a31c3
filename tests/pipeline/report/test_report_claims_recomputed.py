"""Every claim's verdict, recomputed from its measured values and the criterion it states.

For each claim of ``claims.json`` this file holds the rule its ``tolerance`` text states,
written again here: the thresholds are read from that text, the verdict recomputed from the
``measured`` values (and the measured values checked against each other where one is
derived from others: a ratio, a maximum, a difference, a closed form). Checked on the report
built from the tests' small data and on the committed ``reports/claims.json``. A claim
without a rule here fails :func:`test_every_claim_has_a_rule`.
"""

from __future__ import annotations

import itertools
import json
import math
import re
from pathlib import Path

import pytest

from pipeline.report import DEVIATES, NOT_REPRODUCIBLE, REPRODUCED

COMMITTED = Path(__file__).resolve().parents[3] / "reports" / "claims.json"
K_KM3_S2 = 398600.4418
#: Table 1's system (docs/model.md): r2 = (m1 + mt/2)/m l_max, and its perigee radius.
TABLE1_R2_KM = (1e5 + 500.0 / 2) / (1e5 + 500.0 + 500.0) * 100.0
TABLE1_PERIGEE_KM = 6818.0


def _number(text: str, pattern: str) -> float:
    """The number the criterion's text gives where ``pattern`` (with one group) matches."""
    found = re.search(pattern, text)
    assert found, (pattern, text)
    return float(found.group(1))


def _close(a: float, b: float, rel: float = 2e-5, abs_: float = 1e-9) -> bool:
    """Equal to the six significant digits claims.json keeps."""
    return math.isclose(a, b, rel_tol=rel, abs_tol=abs_)


def _same_difference(difference: float, a: float, b: float) -> bool:
    """``difference == a - b``, each of the three to six significant digits."""
    return abs(difference - (a - b)) <= 6e-6 * (abs(a) + abs(b) + abs(difference))


def roll_decay(m, tol, claims):
    limit = _number(tol, r"≤ ([\d.]+) × initial roll")
    amplitude = m["roll_amplitude_end_of_deployment_deg"]
    assert _close(m["ratio"], amplitude / abs(m["initial_roll_deg"]))
    assert _close(m["all_runs"][m["case"]], m["roll_amplitude_end_of_deployment_deg"])
    return m["ratio"] <= limit


def release_at_vertical(m, tol, claims):
    limit = _number(tol, r"\|sin α\| ≤ ([\d.e+-]+)")
    runs = m["runs"].values()
    assert _close(m["max_abs_sin_alpha"], max(r["sin_alpha"] for r in runs), abs_=1e-20)
    assert _close(m["min_alpha_rate_over_n"], min(r["alpha_rate"] for r in runs))
    return m["max_abs_sin_alpha"] <= limit and m["min_cos_alpha"] > 0 and m[
        "min_alpha_rate_over_n"] > 0  # fmt: skip


def pitch_instability(m, tol, claims):
    limit = _number(tol, r"max \|α\| during deployment > ([\d.]+)°")
    assert m["max_abs_pitch_deg"] >= m["max_abs_pitch_during_deployment_deg"] * (1 - 1e-5)
    return m["max_abs_pitch_during_deployment_deg"] > limit


def drift_onset(m, tol, claims):
    onset = _number(tol, r"c/n < ([\d.]+) keeps a steady pitch")
    assert _number(tol, r"c/n > ([\d.]+) drifts") == onset
    rate = _number(tol, r"> ([\d.]+) n\)")
    runs = m["runs"]
    for r in runs:
        assert r["drifts"] == (r["drift_rate"] > rate), r
    below = [r for r in runs if r["c_over_n"] < onset]
    above = [r for r in runs if r["c_over_n"] > onset]
    wrong = [r["c_over_n"] for r in below if r["drifts"]] + [
        r["c_over_n"] for r in above if not r["drifts"]]  # fmt: skip
    assert sorted(m["misclassified_c_over_n"]) == sorted(wrong)
    return bool(below and above and not wrong)


def extrema_over_k(m, tol, claims):
    limit = _number(tol, r"within ([\d.]+) m/s")
    n = math.sqrt(K_KM3_S2 / 7516.0**3)  # the circular case, l_max = 100 km
    found = m["roll_0deg"]
    for k, entry in found.items():
        assert 3 <= int(k) <= 8
        assert _close(entry["predicted_mps"], math.sqrt(3) * n * 1e5 / (math.pi * int(k)))
        if entry["found_mps"] is not None:
            assert _same_difference(entry["difference_mps"], entry["found_mps"],
                                    entry["predicted_mps"])  # fmt: skip
    worst = max(abs(e["difference_mps"]) for e in found.values())
    assert _close(m["max_abs_difference_mps"], worst)
    return bool(found) and worst <= limit


def peaks_and_valleys(m, tol, claims):
    assert "at least one interior maximum and one interior minimum" in tol
    return all(c["maxima"] >= 1 and c["minima"] >= 1 for c in m.values())


def rule_7_4delta(m, tol, claims):
    within = _number(tol, r"within (\d+)%") / 100
    spread = _number(tol, r"scales as r̂\^\(2 ± ([\d.]+)\)")
    ratio = m["error_over_second_order_term_numerical"]
    slope = m["scaling_exponent_in_r2_over_R"]
    assert ratio["min"] <= ratio["max"] and slope["min"] <= slope["max"]
    return (abs(ratio["min"] - 1) <= within and abs(ratio["max"] - 1) <= within
            and abs(slope["min"] - 2) <= spread and abs(slope["max"] - 2) <= spread)  # fmt: skip


def eq26_matches(m, tol, claims):
    limit = _number(tol, r"≤ ([\d.]+) × \|numerical − \(7 \+ 4δ\) r2\|")
    # The largest ratio cannot exceed the largest numerator over the smallest denominator.
    bound = m["max_abs_numerical_minus_eq26_km"] / m["min_abs_numerical_minus_rule_km"]
    assert m["max_ratio"] <= bound * (1 + 1e-5)
    return m["max_ratio"] <= limit


def roll_helps(m, tol, claims):
    small = _number(tol, r"smallest αa \(≤ ([\d.]+)°\)")
    large = _number(tol, r"largest αa \(≥ ([\d.]+)°\)")
    by_alpha = {float(re.fullmatch(r"alpha_a_([\d.]+)deg", k).group(1)): v for k, v in m.items()}
    for v in by_alpha.values():
        assert _same_difference(v["change_at_largest_gamma_km"], v["gain_at_largest_gamma_km"],
                                v["gain_at_gamma0_km"])  # fmt: skip
        assert v["max_gain_with_roll_km"] >= v["gain_at_largest_gamma_km"] * (1 - 1e-5)
    smalls = [a for a in by_alpha if a <= small]
    larges = [a for a in by_alpha if a >= large]
    s, g = by_alpha[min(smalls)], by_alpha[max(larges)]
    return s["change_at_largest_gamma_km"] > 0 and g["max_gain_with_roll_km"] < g[
        "gain_at_gamma0_km"]  # fmt: skip


def fourteen_times(m, tol, claims):
    near = _number(tol, r"\|7 \+ 4√3 − 14\| ≤ ([\d.]+)")
    pendulum = _number(tol, r"δ = √3 sin αa within ([\d.]+)")
    bound = 7 + 4 * math.sqrt(3)
    assert _close(m["seven_plus_four_sqrt3"], bound)
    return (abs(bound - 14) <= near and m["max_pendulum_error_delta"] <= pendulum
            and m["max_rule_ratio_planar"] <= bound * (1 + 1e-6))  # fmt: skip


def inclination_small(m, tol, claims):
    limit = _number(tol, r"max \|i2\| < ([\d.]+)°")
    assert _close(m["max_abs_inclination_change_deg"], max(m["by_initial_roll_deg"].values()))
    return m["max_abs_inclination_change_deg"] < limit


def _implied_r2_km(e: float, gain_km: float, da_km: float, from_perigee: bool) -> float:
    """A Table 1 row's ``r2``: released at perigee with the tether vertical, ``rp + r2`` is
    the new perigee, so ``2 a2 = (rp + r2) + Ra2`` (docs/model.md, the row check)."""
    rp = TABLE1_PERIGEE_KM
    a = rp / (1 - e)
    ra2 = rp + gain_km if from_perigee else a * (1 + e) + gain_km
    return 2 * (a + da_km) - ra2 - rp


def table1_cell(m, tol, claims, claim_id):
    cell = _number(tol, r"\|reproduced − paper\| ≤ ([\d.]+) km")
    row = _number(tol, r"inconsistent with r2 by > ([\d.]+) km")
    assert _same_difference(m["difference_km"], m["reproduced_km"], m["paper_km"])
    e = re.fullmatch(r"table1\.e=([\d.]+)\.\w+", claim_id).group(1)
    gain = claims[f"table1.e={e}.apogee_gain"]["measured"]["paper_km"]
    da = claims[f"table1.e={e}.semimajor_axis_gain"]["measured"]["paper_km"]
    implied = [_implied_r2_km(float(e), gain, da, p) for p in (True, False)]
    assert _close(m["paper_row_implied_r2_km"], implied[0], abs_=1e-3)
    if abs(m["difference_km"]) <= cell:
        return REPRODUCED
    consistent = min(abs(r - TABLE1_R2_KM) for r in implied) <= row
    return DEVIATES if consistent else NOT_REPRODUCIBLE


def gain_increases(m, tol, claims):
    assert "strictly increases with e" in tol

    def by_e(values: dict) -> list[float]:
        return [v for _, v in sorted((float(e), v) for e, v in values.items())]

    gains, eq12 = by_e(m["apogee_gain_from_perigee_km"]), by_e(m["apogee_gain_eq12_km"])
    assert m["eq12_increasing"] == all(b > a for a, b in itertools.pairwise(eq12))
    if "eccentricities" in m:  # a long sweep: the rows shown; the verdict is on every row
        return "first_not_increasing" not in m
    increasing = all(b > a for a, b in itertools.pairwise(gains))
    assert increasing == ("first_not_increasing" not in m)
    return increasing


def _percent(text: str, pattern: str) -> float:
    return _number(text, pattern) / 100.0


def fidelity_extrema(m, tol, claims):
    limit = _percent(tol, r"within (\d+)% of the rigid curve's swing")
    for case in m["cases"].values():
        assert _close(case["shift_over_swing"], abs(case["gain_shift_km"]) / case["swing_km"])
    assert _close(
        m["max_shift_over_swing"], max(c["shift_over_swing"] for c in m["cases"].values())
    )
    return m["max_shift_over_swing"] <= limit and m["peaks_above_valleys"]


def fidelity_rule(m, tol, claims):
    limit = _percent(tol, r"\) r̂² R within (\d+)%")
    ratio = m["error_over_second_order_term"]
    return abs(ratio["min"] - 1) <= limit and abs(ratio["max"] - 1) <= limit


def fidelity_roll(m, tol, claims):
    limit = _percent(tol, r"is within (\d+)% of it")
    rigid, elastic = m["rigid_km"], m["flexible_km"]
    change = max(abs(elastic[k] - rigid[k]) / abs(rigid[k]) for k in rigid)
    # from differences of six-digit gains: a few 1e-5 of the change
    assert _close(m["max_relative_change"], change, rel=1e-3)
    same_sign = all((elastic[k] > 0) == (rigid[k] > 0) for k in rigid)
    assert m["same_sign"] == same_sign
    return same_sign and change <= limit


def fidelity_slack(m, tol, claims):
    assert "exactly where its rigid run is not taut" in tol
    assert m["slack_where_rigid_taut"] <= m["slack_cases"] <= m["cases"]
    assert m["agreeing_cases"] <= m["cases"] - m["slack_where_rigid_taut"]
    return m["agreeing_cases"] == m["cases"]


def fidelity_gain_increases(m, tol, claims):
    assert "strictly increases with e" in tol
    assert m["eccentricity"] == sorted(m["eccentricity"])
    return all(b > a for a, b in itertools.pairwise(m["gain_from_perigee_km"]))


_EA = r"\.EA=\d[.\d]*e[+-]\d+"
RULES = {
    rf"fidelity\.extrema_gains{_EA}": fidelity_extrema,
    rf"fidelity\.rule_7_plus_4delta{_EA}": fidelity_rule,
    rf"fidelity\.roll_effect{_EA}": fidelity_roll,
    rf"fidelity\.taut_predicts_slack{_EA}": fidelity_slack,
    rf"fidelity\.gain_increases_with_e{_EA}": fidelity_gain_increases,
    r"fig3\.roll_decay": roll_decay,
    r"fig3\.release_at_vertical": release_at_vertical,
    r"fig3\.fast_deployment_pitch_instability": pitch_instability,
    r"fig4\.exponential_drift_onset": drift_onset,
    r"fig5\.extrema_at_53\.4_over_k": extrema_over_k,
    r"fig5\.peaks_and_valleys": peaks_and_valleys,
    r"fig5\.rule_7_plus_4delta": rule_7_4delta,
    r"fig5\.eq26_matches_numerical": eq26_matches,
    r"fig6\.roll_helps_small_pitch_hurts_large": roll_helps,
    r"fig6\.fourteen_times_rule": fourteen_times,
    r"fig7\.inclination_change_small": inclination_small,
    r"table1\.e=[\d.]+\.(apogee_gain|semimajor_axis_gain)": table1_cell,
    r"table1\.gain_increases_with_e": gain_increases,
}


def _rule(claim_id: str):
    matches = [rule for pattern, rule in RULES.items() if re.fullmatch(pattern, claim_id)]
    assert len(matches) == 1, f"no rule (or several) for the claim {claim_id!r}"
    return matches[0]


def _expected(claim: dict, claims: dict) -> str:
    rule = _rule(claim["id"])
    args = (claim["measured"], claim["tolerance"], claims)
    verdict = rule(*args, claim["id"]) if rule is table1_cell else rule(*args)
    if isinstance(verdict, bool):
        verdict = REPRODUCED if verdict else DEVIATES
    return verdict


def _committed() -> dict:
    return {c["id"]: c for c in json.loads(COMMITTED.read_text())}


def test_every_claim_has_a_rule(report):
    """Each claim of the tests' report and of the committed one has exactly one rule here."""
    for claim_id in {*report[2], *_committed()}:
        _rule(claim_id)
    assert len(report[2]) >= 15


def test_the_verdicts_of_the_tests_report_follow_their_criteria(report):
    claims = report[2]
    for claim_id, claim in claims.items():
        assert claim["verdict"] == _expected(claim, claims), (claim_id, claim["measured"])


def test_the_verdicts_of_the_committed_report_follow_their_criteria():
    claims = _committed()
    assert len(claims) >= 20
    for claim_id, claim in claims.items():
        assert claim["verdict"] == _expected(claim, claims), (claim_id, claim["measured"])


@pytest.mark.parametrize(("claim_id", "change", "flips_to"), [
    ("fig7.inclination_change_small", ("max_abs_inclination_change_deg", 1.5), DEVIATES),
    ("fig3.roll_decay", ("ratio", 0.9), DEVIATES),
    ("table1.e=0.5.apogee_gain", ("difference_km", 3.0), DEVIATES),
])  # fmt: skip
def test_a_rule_follows_the_measured_value(claim_id, change, flips_to):
    """The rules read the values: the committed claim with a value moved past its threshold
    (and its derived values kept in step) is judged otherwise."""
    claims = json.loads(json.dumps(_committed()))
    measured = claims[claim_id]["measured"]
    key, value = change
    measured[key] = value
    if key == "max_abs_inclination_change_deg":
        measured["by_initial_roll_deg"]["30"] = value
    if key == "ratio":
        measured["roll_amplitude_end_of_deployment_deg"] = value * measured["initial_roll_deg"]
        measured["all_runs"][measured["case"]] = measured["roll_amplitude_end_of_deployment_deg"]
    if key == "difference_km":
        measured["reproduced_km"] = measured["paper_km"] + value
    assert _expected(claims[claim_id], claims) == flips_to
