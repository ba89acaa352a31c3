"""The composition cache (:func:`pipeline.config.compose.compose`): a kept composition is the one
Hydra composes, an edit to ``conf/`` is never served stale, and a damaged, unsafe or
unaccepted entry is never used."""

from __future__ import annotations

import json
import os
import shutil

import pytest
from omegaconf import OmegaConf

from pipeline.config import compose as composition

STUDIES = sorted(p.stem for p in (composition.CONF_DIR / "study").glob("*.yaml"))


@pytest.fixture
def cache(tmp_path, monkeypatch):
    """A private, empty cache and no compositions held by this process."""
    monkeypatch.setenv("TETHERLIFT_CACHE", str(tmp_path / "cache"))
    monkeypatch.setattr(composition, "_COMPOSED", {})
    monkeypatch.setattr(composition, "_PENDING", {})
    return tmp_path / "cache" / "compositions"


def resolved(overrides: list[str]) -> dict:
    return OmegaConf.to_container(composition.compose(overrides), resolve=True)


def hydra_composes(overrides: list[str]) -> dict:
    return OmegaConf.to_container(composition._hydra_compose(overrides), resolve=True)


def forbid_hydra(monkeypatch) -> None:
    def refuse(overrides, nodes=None):
        raise AssertionError(f"Hydra composed {overrides} although it was kept")

    monkeypatch.setattr(composition, "_hydra_compose", refuse)


@pytest.mark.parametrize(
    "overrides",
    [[]]
    + [[f"+study={s}"] for s in STUDIES]
    + [
        ["+study=fig5", "deployment.rate_mps=7", "outputs.trajectories=none"],
        ["+study=single", "integrator=reference", "orbit=elliptic_paper"],
        ["+study=single", "paths.data=/tmp/somewhere"],
    ],
)
def test_a_kept_composition_is_the_one_hydra_composes(cache, monkeypatch, overrides):
    first = resolved(overrides)
    composition.save_compositions()
    assert len(list(cache.glob("*.json"))) == 1
    composition._COMPOSED.clear()
    forbid_hydra(monkeypatch)  # the second composition must come from the file
    assert resolved(overrides) == first
    monkeypatch.undo()
    assert first == hydra_composes(overrides)


def test_interpolations_are_resolved_when_read_not_when_kept(cache, monkeypatch):
    composition.compose(["+study=single", "paths.data=/tmp/a"])
    composition.save_compositions()
    (entry,) = cache.glob("*.json")
    kept = json.loads(entry.read_text())["config"]
    assert kept["paths"]["reports"] == "${paths.data}/reports"
    composition._COMPOSED.clear()
    forbid_hydra(monkeypatch)
    assert resolved(["+study=single", "paths.data=/tmp/a"])["paths"]["reports"] == "/tmp/a/reports"


@pytest.fixture
def conf_copy(tmp_path, monkeypatch):
    """A copy of ``conf/`` that Hydra composes from (as an edited checkout would)."""
    from hydra.core.global_hydra import GlobalHydra

    copy = tmp_path / "conf"
    shutil.copytree(composition.CONF_DIR, copy)
    monkeypatch.setattr(composition, "CONF_DIR", copy)
    GlobalHydra.instance().clear()
    yield copy
    GlobalHydra.instance().clear()  # the next composition initializes with the real conf/


def test_an_edit_to_any_config_file_composes_afresh(cache, conf_copy):
    radius = resolved(["+study=single"])["orbit"]["perigee_radius_km"]
    composition.save_compositions()
    orbit = conf_copy / "orbit" / "circular_paper.yaml"
    orbit.write_text(orbit.read_text().replace(f"{radius}", f"{radius + 100.0}"))
    composition._COMPOSED.clear()
    assert resolved(["+study=single"])["orbit"]["perigee_radius_km"] == radius + 100.0
    # a new file is an input too: a new study composes at once
    (conf_copy / "study" / "mine.yaml").write_text("# @package _global_\nstudy:\n  name: mine\n")
    assert resolved(["+study=mine"])["study"]["name"] == "mine"


def test_a_damaged_entry_is_composed_again_and_replaced(cache, monkeypatch):
    expected = resolved(["+study=fig4"])
    composition.save_compositions()
    (entry,) = cache.glob("*.json")
    entry.write_bytes(entry.read_bytes()[:40])  # a torn or truncated file
    composition._COMPOSED.clear()
    assert resolved(["+study=fig4"]) == expected
    composition.save_compositions()
    json.loads(entry.read_text())  # whole again
    composition._COMPOSED.clear()
    forbid_hydra(monkeypatch)
    assert resolved(["+study=fig4"]) == expected


def test_an_entry_others_can_write_is_not_read(cache, monkeypatch):
    expected = resolved(["+study=fig4"])
    composition.save_compositions()
    (entry,) = cache.glob("*.json")
    entry.write_text(entry.read_text().replace('"fig4"', '"planted"'))
    cache.chmod(0o777)
    composition._COMPOSED.clear()
    assert resolved(["+study=fig4"]) == expected  # composed by Hydra, not read


def test_hydra_overrides_are_composed_every_time():
    assert composition.composition_key(["hydra.job.name=x"]) is None
    assert composition.composition_key(["+study=fig5"]) != composition.composition_key([])


def test_bad_input_keeps_no_composition(cli, tmp_path):
    cache = tmp_path / "cache"
    env = {"TETHERLIFT_CACHE": str(cache)}
    bad = cli(
        "+study=single",
        "deployment.rate_mps=-5",
        f"paths.data={tmp_path / 'd'}",
        cwd=tmp_path,
        env=env,
    )
    assert bad.returncode == 2, bad.stderr
    assert not cache.exists()
    good = cli(
        "+study=single",
        f"paths.data={tmp_path / 'd'}",
        "outputs.trajectories=none",
        cwd=tmp_path,
        env=env,
    )
    assert good.returncode == 0, good.stderr
    assert list((cache / "compositions").glob("*.json"))


def test_the_cache_keeps_the_most_recently_used(cache, monkeypatch):
    monkeypatch.setattr(composition, "MAX_COMPOSITIONS", 3)

    def age_all() -> None:  # every entry a second older than the next one saved or read
        for entry in cache.glob("*.json"):
            os.utime(entry, ns=(entry.stat().st_mtime_ns - 10**9,) * 2)

    for study in ["fig3", "fig4", "fig6"]:
        resolved([f"+study={study}"])
        composition.save_compositions()
        age_all()
    composition._COMPOSED.clear()
    resolved(["+study=fig3"])  # read from its file: now the most recently used
    resolved(["+study=fig7"])
    composition.save_compositions()
    assert len(list(cache.glob("*.json"))) == 3
    composition._COMPOSED.clear()
    forbid_hydra(monkeypatch)
    for study in ["fig3", "fig6", "fig7"]:
        assert resolved([f"+study={study}"])["study"]["name"] == study
    with pytest.raises(AssertionError, match="Hydra composed"):
        resolved(["+study=fig4"])  # the least recently used went


# -- an entry is verified against its key ----------------------------------------------------


def saved_entry(cache, overrides: list[str]) -> tuple[dict, object]:
    """Compose ``overrides``, save it; the resolved config and its entry's file."""
    expected = resolved(overrides)
    composition.save_compositions()
    (entry,) = cache.glob("*.json")
    composition._COMPOSED.clear()
    return expected, entry


def edit_rate(entry, rate: float) -> None:
    """The entry's rate changed in place, its digest left as it was (an edit, or rot)."""
    kept = json.loads(entry.read_text())
    kept["config"]["deployment"]["rate_mps"] = rate
    entry.write_text(json.dumps(kept))


DAMAGE = {
    "an edited rate": lambda entry: edit_rate(entry, 3.0),
    "another object": lambda entry: entry.write_text('{"defaults": 1}'),
    "a bare composition": lambda entry: entry.write_text(
        json.dumps(json.loads(entry.read_text())["config"])
    ),
    "a JSON list": lambda entry: entry.write_text("[1, 2]"),
    "no digest": lambda entry: entry.write_text(
        json.dumps({**json.loads(entry.read_text()), "sha256": None})
    ),
}


@pytest.mark.parametrize("damage", DAMAGE)
def test_an_entry_that_does_not_match_its_digest_is_composed_afresh_and_replaced(
    cache, monkeypatch, damage
):
    overrides = ["+study=single", "deployment.rate_mps=17"]
    expected, entry = saved_entry(cache, overrides)
    DAMAGE[damage](entry)
    assert resolved(overrides) == expected  # composed by Hydra, not read
    composition.save_compositions()  # the composition replaces the bad entry
    composition._COMPOSED.clear()
    forbid_hydra(monkeypatch)
    assert resolved(overrides) == expected


def test_another_keys_entry_is_not_served(cache, monkeypatch):
    """A whole, well-signed entry under another key's name (a copied or renamed file)."""
    _, fig4_entry = saved_entry(cache, ["+study=fig4"])
    fig4_entry.rename(cache.parent / "fig4.json")
    fig6, fig6_entry = saved_entry(cache, ["+study=fig6"])
    (cache.parent / "fig4.json").replace(fig6_entry)  # fig6's file now holds fig4's entry
    assert resolved(["+study=fig6"]) == fig6


def test_a_composition_is_the_same_composed_or_read_back(cache, monkeypatch):
    """What a miss serves is what the entry gives back on a hit (its JSON), type for type."""
    overrides = ["+study=fig5", "outputs.sample_dt_s=2", "runner.workers=1"]
    first = resolved(overrides)
    fresh = composition._COMPOSED[composition.composition_key(overrides)]
    composition.save_compositions()
    composition._COMPOSED.clear()
    forbid_hydra(monkeypatch)
    again = resolved(overrides)
    read = composition._COMPOSED[composition.composition_key(overrides)]
    assert json.dumps(fresh, sort_keys=True) == json.dumps(read, sort_keys=True)
    assert fresh == read and first == again


def test_a_composition_json_would_change_is_not_kept(cache):
    """A mapping with an integer key comes back from JSON with a string key: such a
    composition is served as Hydra gives it, and never kept."""
    node = composition.compose(["+study=single", "+study.extra={1: 2}"])
    assert OmegaConf.to_container(node)["study"]["extra"] == {1: 2}
    assert composition._PENDING == {}
    composition.save_compositions()
    assert not cache.exists() or not list(cache.glob("*.json"))


def test_a_scheme_registered_after_a_composition_is_given_to_hydra(cache, monkeypatch):
    """The key covers the plug-in schemes; so does what Hydra is given, at every
    composition (registration was done once a process, whatever the key said)."""
    import tetherlift as tl

    resolved(["+study=single"])  # plug-in options given to Hydra before the scheme exists

    class Steady(tl.Uniform):
        name = "steady-test"

    monkeypatch.setitem(tl.SCHEMES._items, "steady-test", Steady)
    cfg = resolved(["+study=single", "deployment=steady-test", "deployment.rate_mps=12"])
    assert cfg["deployment"] == {"scheme": "steady-test", "rate_mps": 12}
