"""A caption cannot drift from its figure: checked on the matplotlib artists each study's
``render`` draws (real data, real figures).

Both ways: every style word a figure's text uses ("dashed", "ringed in red", "×") is the
words of a look of :data:`pipeline.report.style.LOOKS` that some drawn line or mark has; and
every drawn line or mark has a legend entry (its colour, and its line style or its marker)
or a look whose words the figure's text uses. A figure's text is its caption (the
reproduction's key, for a paper figure), its panel titles and its stamp.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from matplotlib.colors import same_color, to_rgba

from pipeline.report._io import ReportFiles
from pipeline.report.data import ReportData
from pipeline.report.sections import sections
from pipeline.report.style import LOOKS

#: Words that name how a line or a mark is drawn: any of them in a figure's text must be
#: part of a look's words (a caption that says "open circles" while LOOKS has no such look
#: fails, whatever is drawn).
STYLE_VOCABULARY = (
    "solid", "dashed", "dotted", "dash-dotted", "circles", "circle", "open", "ringed", "dots",
    "crosses", "×", "triangles", "stars", "squares", "diamonds",
)  # fmt: skip

#: Small design studies, through the command line (each study's report reads its own files).
DESIGN_STUDIES = {
    "dispersion": ["+study=dispersion", "study.dispersion.n=40"],
    "sensitivity": ["+study=sensitivity", "study.sensitivity.n=8",
                    "study.sensitivity.bootstrap=50"],
    "optimize": [  # enough robust trials for a feasible one: the dashed curves
        "+study=optimize", "study.optimize.batch=6", "study.optimize.samples=4",
        "study.optimize.designs.uniform.trials=6",
        "study.optimize.designs.uniform.robust_trials=0",
        "study.optimize.designs.profile.trials=18",
        "study.optimize.designs.profile.robust_trials=6", "outputs.sinks=[mcap]",
    ],
    "elliptic": ["+study=elliptic", "study.sweep.orbit.eccentricity=[0.0, 0.5]",
                 # 240 deg at e = 0.5: a run not released; slack runs at both ends
                 "study.sweep.orbit.true_anomaly_deg=[0, 90, 180, 240, 300, 345]"],
}  # fmt: skip


@pytest.fixture(scope="module")
def design_data(tmp_path_factory, study_data) -> Path:
    root = tmp_path_factory.mktemp("design")
    # optimize draws the best uniform rate of the Fig. 5 grid beside its laws
    shutil.copytree(study_data[0] / "fig5", root / "d" / "fig5")
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    for args in DESIGN_STUDIES.values():
        out = subprocess.run(
            [sys.executable, "-m", "pipeline", *args, "runner.workers=2", "paths.data=d",
             "paths.reports=r"],
            cwd=root, capture_output=True, text=True, timeout=600, env=env,
        )  # fmt: skip
        assert out.returncode == 0, out.stderr[-3000:]
    return root / "d"


def _figure(data: ReportData, study: str, tmp_path: Path, stamp: str = ""):
    with ReportFiles.staging(tmp_path / study) as out:
        (tmp_path / study).mkdir(exist_ok=True)
        out.stamps[study] = stamp
        sections()[study].render(data, out)
        return out.figures[study]


def figure_text(fig, study: str) -> str:
    """What a reader reads beside the drawn artists: the caption and the key, the titles."""
    module = sections()[study]
    parts = [getattr(module, "CAPTION", ""), getattr(module, "KEY", "")]
    parts += [ax.get_title() for ax in fig.axes]
    if fig._suptitle is not None:
        parts.append(fig._suptitle.get_text())
    return " ".join(parts)


def _none(value) -> bool:
    return value is None or str(value).lower() in ("none", "", " ")


def _color(line) -> tuple:
    """The colour a reader sees of a line: its line's, else its marker's face or edge."""
    if not _none(line.get_linestyle()):
        return to_rgba(line.get_color())
    face = line.get_markerfacecolor()
    return to_rgba(line.get_markeredgecolor() if _none(face) else face)


def _matches(look, line) -> bool:
    """The line is drawn with ``look`` (its style, marker, fill and set colours)."""
    kwargs = dict(look.kwargs)
    ls = kwargs.get("linestyle")
    if ls is not None and (_none(ls) != _none(line.get_linestyle())
                           or (not _none(ls) and line.get_linestyle() != ls)):  # fmt: skip
        return False
    marker = kwargs.get("marker")
    if marker is not None and line.get_marker() != marker:
        return False
    if marker is None and not _none(line.get_marker()):
        return False
    face = kwargs.get("markerfacecolor")
    if face is not None and _none(face) != _none(line.get_markerfacecolor()):
        return False
    edge = kwargs.get("markeredgecolor")
    return edge is None or same_color(edge, line.get_markeredgecolor())


def _zero_line(line) -> bool:
    """A line across the panel at y = 0 or x = 0 (``axhline(0)``): the axis' own reference,
    read from its tick labels."""
    x, y = (np.asarray(v, dtype=float) for v in line.get_data())
    return (np.all(y == 0) and np.array_equal(x, [0, 1])) or (
        np.all(x == 0) and np.array_equal(y, [0, 1])
    )


def drawn_lines(fig) -> list:
    """Every line and mark drawn with data in the figure's panels (less :func:`_zero_line`)."""
    lines = []
    for ax in fig.axes:
        for line in ax.get_lines():
            x, y = (np.asarray(v, dtype=float) for v in line.get_data())
            if (line.get_visible() and x.size and np.isfinite(x).any()
                    and np.isfinite(y).any() and not _zero_line(line)):  # fmt: skip
                lines.append(line)
    return lines


def legend_handles(fig) -> list:
    legends = [ax.get_legend() for ax in fig.axes] + list(fig.legends)
    return [h for leg in legends if leg is not None for h in leg.legend_handles
            if hasattr(h, "get_linestyle") and hasattr(h, "get_marker")]  # fmt: skip


def _grey(color) -> bool:
    r, g, b, _ = to_rgba(color)
    return r == g == b


def _in_legend(line, handles) -> bool:
    """A legend entry of the line's colour shares its line style or its marker; a grey entry
    of a mark alone stands for that mark in any colour (``× no release`` beside curves of
    several colours)."""
    for h in handles:
        if _none(h.get_linestyle()) and _grey(_color(h)) and h.get_marker() == line.get_marker():
            return True
        if not same_color(_color(h), _color(line)):
            continue
        same_line = not _none(line.get_linestyle()) and h.get_linestyle() == line.get_linestyle()
        same_marker = not _none(line.get_marker()) and h.get_marker() == line.get_marker()
        if same_line or same_marker:
            return True
    return False


def _words_in(text: str, words: str) -> bool:
    return re.search(rf"(?<!\w){re.escape(words)}(?!\w)", text) is not None


def style_problems(fig, study: str) -> list[str]:
    """What a reader would find unexplained or wrongly explained in the figure."""
    text = figure_text(fig, study)
    lines, handles = drawn_lines(fig), legend_handles(fig)
    used = {name: look for name, look in LOOKS.items() if _words_in(text, look.words)}
    problems = []
    for name, look in used.items():
        if not any(_matches(look, line) for line in lines):
            problems.append(f"the text says {look.words!r} ({name}); nothing is drawn so")
    rest = text
    for look in sorted(used.values(), key=lambda lk: -len(lk.words)):
        rest = rest.replace(look.words, " ")
    for word in STYLE_VOCABULARY:
        if _words_in(rest, word):
            problems.append(f"the text says {word!r}, which is no look of style.LOOKS")
    for line in lines:
        if _in_legend(line, handles) or any(_matches(lk, line) for lk in used.values()):
            continue
        problems.append(
            f"{line.axes.get_title() or 'a panel'}: a line (style {line.get_linestyle()!r}, "
            f"marker {line.get_marker()!r}, colour {_color(line)}) has neither a legend entry "
            "nor a caption word"
        )
    return problems


PAPER = ["fig3", "fig4", "fig5", "fig6", "fig7"]


@pytest.mark.parametrize("study", PAPER)
def test_every_paper_figure_says_what_it_draws(study_data, read_state_of, tmp_path, study):
    data_dir, trajectories = study_data
    fig = _figure(ReportData(data_dir, read_state_of(trajectories)), study, tmp_path)
    assert drawn_lines(fig)
    assert style_problems(fig, study) == []


@pytest.mark.parametrize("study", list(DESIGN_STUDIES))
def test_every_design_figure_says_what_it_draws(design_data, tmp_path, study):
    fig = _figure(ReportData(design_data), study, tmp_path)
    assert drawn_lines(fig)
    assert style_problems(fig, study) == []


def test_the_checks_see_a_caption_word_without_its_look_and_a_line_without_a_key(
    study_data, read_state_of, tmp_path
):
    """The check itself: a dashed line added to a figure without a legend entry, and a style
    word its text uses that nothing drawn has, are both reported."""
    data_dir, trajectories = study_data
    fig = _figure(ReportData(data_dir, read_state_of(trajectories)), "fig7", tmp_path)
    assert style_problems(fig, "fig7") == []
    ax = fig.axes[0]
    ax.plot([10, 20], [0.01, 0.02], "--", color="tab:purple")
    ax.set_title(f"{ax.get_title()} {LOOKS['slack'].words}; open circles")
    problems = style_problems(fig, "fig7")
    assert any("neither a legend entry" in p and "'--'" in p for p in problems), problems
    assert any("'open'" in p for p in problems), problems


def test_a_changed_study_says_so_on_the_figure(tmp_path):
    """The figure of data not of the paper's configuration carries that line itself (and
    the committed report's, of the paper's configuration, none)."""
    args = ["+study=fig7", "study.sweep.deployment.rate_mps=[4, 10, 20]",
            "study.sweep.initial.roll_deg=[10.0]", "paths.data=d", "paths.reports=r"]  # fmt: skip
    out = subprocess.run([sys.executable, "-m", "pipeline", *args], cwd=tmp_path,
                         capture_output=True, text=True, timeout=300)  # fmt: skip
    assert out.returncode == 0, out.stderr[-3000:]
    svg = (tmp_path / "r/fig7.svg").read_text()
    assert "Not the paper&#39;s configuration: study.sweep.deployment.rate_mps" in svg or (
        "Not the paper's configuration: study.sweep.deployment.rate_mps" in svg
    )
    committed = Path(__file__).parents[3] / "reports" / "fig7.svg"
    assert "configuration" not in committed.read_text()
