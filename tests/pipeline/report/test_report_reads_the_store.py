"""The report reads the store only: whether a study's data are the paper's configuration is
recorded in the table's provenance when the study is planned (with a digest of the study's
files), and building the report composes nothing."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys

import pyarrow.parquet as pq

from pipeline.config.sources import CONF_DIR, study_sources_digest
from pipeline.store.journal import PROVENANCE_KEY, read_provenance

#: Build the report of the data in ``d`` and list what it imported of composition.
BUILD = """
import json, sys
from pipeline.report import build_report
build_report("d", "r", ["dispersion"])
composing = ("hydra", "omegaconf")
print(json.dumps(sorted(m for m in sys.modules
                        if m.split(".")[0] in composing or m == "pipeline.config.compose")))
"""


def test_the_report_composes_nothing_and_reads_the_label_from_the_provenance(cli, tmp_path):
    out = cli("+study=dispersion", "study.dispersion.n=12", "outputs.trajectories=false",
              "paths.data=d", cwd=tmp_path)  # fmt: skip
    assert out.returncode == 0, out.stderr
    table = tmp_path / "d/dispersion/metrics.parquet"
    paper = read_provenance(table)["paper_configuration"]
    assert paper["study"] == "dispersion"
    assert paper["sources_sha256"] == study_sources_digest("dispersion")
    assert paper["differences"] == [["study.dispersion.n", 12, 2000]]
    built = subprocess.run([sys.executable, "-c", BUILD], cwd=tmp_path, capture_output=True,
                           text=True, timeout=300)  # fmt: skip
    assert built.returncode == 0, built.stderr
    assert json.loads(built.stdout.splitlines()[-1]) == []
    claims = json.loads((tmp_path / "r/claims.json").read_text())
    notes = {c["configuration"] for c in claims if c["artefact"].startswith("dispersion")}
    assert notes in (set(), {"differs: study.dispersion.n = 12 (paper's study: 2000)"})
    assert "study.dispersion.n = 12 (paper's study: 2000)" in (tmp_path / "r/index.md").read_text()

    # Data computed before the study's files changed are not called the paper's: the digest
    # the table carries is no longer the files'.
    record = read_provenance(table)
    record["paper_configuration"] = {**paper, "differences": [], "sources_sha256": "0" * 64}
    data = pq.read_table(table)
    meta = {**(data.schema.metadata or {}), PROVENANCE_KEY: json.dumps(record).encode()}
    pq.write_table(data.replace_schema_metadata(meta), table)
    rebuilt = subprocess.run([sys.executable, "-c", BUILD], cwd=tmp_path, capture_output=True,
                             text=True, timeout=300)  # fmt: skip
    assert rebuilt.returncode == 0, rebuilt.stderr
    index = (tmp_path / "r/index.md").read_text()
    assert "conf/study/dispersion.yaml = as these data were computed" in index


def test_the_sources_digest_follows_an_edit_of_the_study_file(tmp_path):
    conf = tmp_path / "conf"
    shutil.copytree(CONF_DIR, conf)
    before = study_sources_digest("fig5", conf)
    assert before == study_sources_digest("fig5")  # the files, not where they are
    study = conf / "study/fig5.yaml"
    study.write_text(study.read_text().replace("step: 0.25}", "step: 0.5}"))
    assert study_sources_digest("fig5", conf) != before
    assert study_sources_digest("fig4", conf) == study_sources_digest("fig4")
