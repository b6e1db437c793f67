"""Objects found without labels (label-free masks) are named by a person: `pogs-bt label`
writes labels into a saved model, a load_model labels: mapping sets them for a run, and
a query on unlabelled objects says how."""

from __future__ import annotations

import json
import textwrap
from pathlib import Path

import pytest

from pogs_bt.cli import main
from pogs_bt.clock import SimClock
from pogs_bt.mission import load
from pogs_bt.motion.config import RobotSettings
from pogs_bt.runner import execute, prepare
from pogs_bt.sim.oracle_model import oracle_model
from pogs_bt.sim.world import SimSettings, SimWorld


@pytest.fixture(scope="module")
def unlabelled_model(tmp_path_factory) -> Path:
    """The iron scene's model saved with its labels taken away (as tabletop masks give)."""
    world = SimWorld(RobotSettings(), SimClock(), SimSettings(scene="iron_shelf"))
    model = oracle_model(world)
    world.close()
    for o in model.objects:
        o.label = ""
    folder = tmp_path_factory.mktemp("model") / "unlabelled"
    model.save(folder)
    return folder


def _mission(folder: Path, model: Path, labels: str = "") -> Path:
    path = folder / "query.yaml"
    path.write_text(
        textwrap.dedent(
            f"""\
            mission: query
            world: {{backend: sim, scene: iron_shelf}}
            tree:
              sequence:
                children:
                  - load_model: {{directory: "{model}"{labels}}}
                  - query: {{text: "the clothes iron"}}
            """
        ),
        encoding="utf-8",
    )
    return path


def _run(path: Path):
    run = prepare(load(path, trust_paths=True), None)
    result, _ = execute(run)
    return result, run


def test_a_query_on_unlabelled_objects_says_how_to_name_them(unlabelled_model, tmp_path):
    result, run = _run(_mission(tmp_path, unlabelled_model))
    assert result.outcome.value == "failed"
    (failed,) = run.runtime.events.of_kind("query_failed")
    assert "objects without labels" in failed["reason"] and "pogs-bt label" in failed["reason"]


def test_a_load_model_labels_mapping_names_them_for_the_run(unlabelled_model, tmp_path):
    objects = json.loads((unlabelled_model / "meta.json").read_text())["scene_model"]["objects"]
    iron = next(o for o in objects if o["name"].startswith("clothes_iron"))
    labels = f", labels: {{{iron['id']}: clothes iron}}"  # an id as YAML gives it: a number
    result, run = _run(_mission(tmp_path, unlabelled_model, labels))
    assert result.outcome.value == "succeeded", result.message
    (query,) = run.runtime.events.of_kind("query")
    assert query["name"] == iron["name"] and query["label"] == "clothes iron"
    # the saved model itself is unchanged
    again = json.loads((unlabelled_model / "meta.json").read_text())["scene_model"]["objects"]
    assert all(not o["label"] for o in again)


def test_pogs_bt_label_writes_labels_into_the_model(unlabelled_model, tmp_path, capsys):
    import shutil

    folder = tmp_path / "model"
    shutil.copytree(unlabelled_model, folder)
    objects = json.loads((folder / "meta.json").read_text())["scene_model"]["objects"]
    iron = next(o for o in objects if o["name"].startswith("clothes_iron"))
    assert main(["label", str(folder), "--set", f'{iron["id"]}="clothes iron"']) == 0
    assert f"{iron['name']}: clothes iron" in capsys.readouterr().out
    saved = json.loads((folder / "meta.json").read_text())["scene_model"]["objects"]
    assert {o["name"]: o["label"] for o in saved}[iron["name"]] == "clothes iron"
    result, _ = _run(_mission(tmp_path, folder))
    assert result.outcome.value == "succeeded", result.message
    assert main(["label", str(folder), "--set", "99=shoe"]) == 2  # no object 99
    assert "no object '99'" in capsys.readouterr().err
