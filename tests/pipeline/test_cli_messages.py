"""What the command line says, read the way a user reads it: one line for a mistake (never
Hydra's grammar, search path or link), each reason of an outcome once, descriptions that end
where their sentence ends, a count with its noun agreeing. In-process: these are messages."""

from __future__ import annotations

import logging
import re

import pytest

from pipeline.app import help_text, run_summary
from pipeline.config.compose import check_overrides, first_sentence, study_descriptions
from pipeline.errors import ConfigError, count

#: What Hydra's own errors carry and a one-line message must not.
HYDRA_NOISE = re.compile(r"hydra\.cc|search path|provider=|pkg://|EQUAL|<EOF>", re.I)


@pytest.mark.parametrize(
    ("override", "names"),
    [
        ("+study=", ("study", "+study=NAME", "fig5")),
        ("+study", ("+study", "+study=VALUE", "--help")),
        ("integrator=", ("integrator", "integrator=NAME", "fast")),
        ("deployment.rate_mps", ("deployment.rate_mps", "=VALUE")),
        ("deployment.rate_mps=[1", ("deployment.rate_mps=[1",)),
        ("initial.roll_deg={a: 1", ("initial.roll_deg={a: 1",)),
    ],
)
def test_a_malformed_override_is_one_line_naming_it(override, names):
    with pytest.raises(ConfigError) as raised:
        check_overrides([override] if override.startswith("+study") else ["+study=fig5", override])
    message = str(raised.value)
    assert "\n" not in message
    assert not HYDRA_NOISE.search(message), message
    for name in names:
        assert name in message, message


def test_a_deletion_needs_no_value():
    # ``~KEY`` removes a key: no '=' is right there.
    overrides = ["+study=fig5", "~outputs.sample_dt_s"]
    assert check_overrides(overrides) == overrides


@pytest.mark.parametrize(
    ("reason", "parts"),
    [
        ("flipped", ["flipped"]),
        ("flipped; slack", ["flipped", "slack"]),
        ("tumbling; slack", ["tumbling", "slack"]),
        ("timeout", ["timeout"]),
        ("something new", ["something new"]),
    ],
)
def test_a_run_not_released_gives_each_reason_once(reason, parts):
    line = run_summary({"run_id": "0" * 16, "status": "no_release", "status_reason": reason})
    assert line.startswith(f"run {'0' * 16}: no_release (")
    for part in parts:
        assert line.count(part) == 1, line
    assert line.count(reason) <= 1, line


def test_every_known_reason_is_explained():
    line = run_summary(
        {"run_id": "1" * 16, "status": "no_release", "status_reason": "flipped; slack"}
    )
    assert "flipped: the payload stays below the orbiter" in line
    assert "slack: the tether's tension went negative" in line


def test_every_study_is_described_by_a_whole_sentence():
    descriptions = study_descriptions()
    assert {"fig5", "elliptic", "optimize", "sensitivity"} <= set(descriptions)
    for name, text in descriptions.items():
        assert text, name
        assert text[-1] in ".!?)", f"{name}: {text!r} ends mid-sentence"
        assert not text.endswith(("Fig.", "Figs.", "Eq.", "e.g.")), f"{name}: {text!r}"
        assert len(text) <= 200, f"{name}: a description, not the header: {text!r}"


@pytest.mark.parametrize(
    ("text", "sentence"),
    [
        ("Every artefact: Figs. 3-7 and Table 1 (1,000 runs). More here.",
         "Every artefact: Figs. 3-7 and Table 1 (1,000 runs)."),
        ("Where to start (not in the paper). Table 1 releases",
         "Where to start (not in the paper)."),
        ("Eq. 16 at 13.3 m/s, e.g. the peak. Then", "Eq. 16 at 13.3 m/s, e.g. the peak."),
        ("no full stop at all", "no full stop at all"),
        ("v1.5 is a version, not an end. Next", "v1.5 is a version, not an end."),
    ],
)  # fmt: skip
def test_first_sentence(text, sentence):
    assert first_sentence(text) == sentence


def test_help_fits_a_terminal():
    for line in help_text().splitlines():
        assert len(line) <= 100, line


@pytest.mark.parametrize(
    ("n", "text"), [(0, "0 runs"), (1, "1 run"), (2, "2 runs"), (711, "711 runs")]
)
def test_a_count_agrees_with_its_noun(n, text):
    assert count(n, "run") == text


def test_an_optimizer_batch_says_nothing_of_its_hidden_table(caplog):
    """A batch of trials is a plan run on ``.batch-metrics.parquet``: its study line and its
    finished-progress line are the optimizer's business; the trials line says it."""
    from pipeline.studies.optimize import _batch_lines_hidden

    log = logging.getLogger("pipeline")
    with caplog.at_level(logging.INFO, logger="pipeline"):
        with _batch_lines_hidden():
            log.info("study %s: %s, %d journaled", "optimize", "16 runs", 0)
            log.info("%s: %d/%d runs done, %s", "optimize", 4, 16, "0 failed")
            log.info("%s: %d/%d runs done, %s", "optimize", 16, 16, "0 failed")
        log.info("study %s: %s, all cached", "fig5", "711 runs")
    messages = [r.getMessage() for r in caplog.records]
    assert messages == ["optimize: 4/16 runs done, 0 failed", "study fig5: 711 runs, all cached"]


def test_reproduce_leaves_no_study_report_describing_replaced_tables(tmp_path, cli):
    """``reproduce`` runs the studies into DATA and rebuilds the committed report; the report
    the study commands keep in DATA/reports, drawn from tables it replaced, is rebuilt too
    (what ``reproduce`` calls after its build), and one drawn from elsewhere is left alone."""
    from pipeline.app import _refresh_study_report
    from pipeline.report.freshness import is_current

    data = tmp_path / "d"
    ran = cli("+study=table1", f"paths.data={data}", cwd=tmp_path)
    assert ran.returncode == 0, ran.stderr
    assert is_current(data, data / "reports", ["table1"])
    elsewhere = tmp_path / "elsewhere"
    ran = cli("+study=table1", "system.payload_mass_kg=1000", f"paths.data={data}",
              f"paths.reports={elsewhere}", cwd=tmp_path)  # fmt: skip
    assert ran.returncode == 0, ran.stderr
    assert not is_current(data, data / "reports", ["table1"])  # its table was replaced
    foreign = tmp_path / "other-data"
    _refresh_study_report(foreign, elsewhere)  # no report there: nothing to do
    assert not (foreign / "reports").exists()
    _refresh_study_report(data, elsewhere)
    assert is_current(data, data / "reports", ["table1"])


# --- input beyond what a number, a sweep, a port or a path can be ---------------------------


def test_a_number_beyond_a_float_is_one_line():
    import tetherlift as tl

    with pytest.raises(ValueError, match="must be finite, got a number of 311 digits"):
        tl.Uniform(10**310)  # Hydra reads it; the schema refuses it
    with pytest.raises(ConfigError) as raised:  # Hydra's parser cannot read it at all
        check_overrides(["+study=single", f"deployment.rate_mps=1{'0' * 5000}"])
    assert "deployment.rate_mps=1000" in str(raised.value) and len(str(raised.value)) < 400


@pytest.mark.parametrize("override", ["~deployment", "~system", "~release"])
def test_a_run_section_cannot_be_removed(override):
    with pytest.raises(ConfigError, match="every run needs"):
        check_overrides(["+study=single", override])


@pytest.mark.parametrize(
    ("axis", "message"),
    [
        ({"deployment.rate_mps": {"start": 5, "stop": 10, "step": 1e-300}}, "a larger step"),
        ({"deployment.rate_mps": [[12]]}, "each value is a number"),
        ({"deployment.rate_mps": [12, {"a": 1}]}, "each value is a number"),
    ],
)
def test_a_sweep_axis_that_cannot_be_is_one_line(axis, message):
    from pipeline.studies.sweep import sweep_axes

    with pytest.raises(ConfigError, match=message):
        sweep_axes(axis)


def test_a_worker_count_no_machine_has_is_refused():
    from pipeline.execution.study import MAX_WORKERS, _count

    assert _count("runner.workers", MAX_WORKERS, MAX_WORKERS) == MAX_WORKERS
    with pytest.raises(ConfigError, match="at most"):
        _count("runner.workers", 10**30, MAX_WORKERS)


def test_a_path_with_a_name_too_long_is_refused(tmp_path):
    from pipeline.execution.study import check_path

    with pytest.raises(ConfigError, match="longer than a file system allows"):
        check_path("data", str(tmp_path / ("a" * 300)))
    assert check_path("data", str(tmp_path / ("a" * 255))) == tmp_path / ("a" * 255)


@pytest.mark.parametrize(
    ("port", "data_port", "wrong"),
    [(70000, None, "--port"), (-1, None, "--port"), (9090, 70000, "--data-port"),
     (65535, None, "--data-port too"), (9090, None, None), (0, None, None),
     (65535, 9000, None)],
)  # fmt: skip
def test_the_web_viewers_ports_are_checked_first(port, data_port, wrong):
    from pipeline.replay import _port_problem

    problem = _port_problem(port, data_port)
    assert (problem is None) == (wrong is None)
    if wrong:
        assert wrong in problem
