"""Scan -> train -> query end to end (small), the scene model's files, and query failures."""

from __future__ import annotations

import json
from pathlib import Path

from pogs_bt.perception.scene_model import SceneModel
from pogs_bt.runner import run_mission

ROOT = Path(__file__).resolve().parent.parent


def test_scan_and_train_mission_finds_objects_answers_a_query_and_writes_its_files(tmp_path):
    result, run = run_mission(
        ROOT / "missions/scan_and_train.yaml",
        ["views=10", "steps=60"],
        out=tmp_path / "run",
    )
    assert result.exit_code == 0, result.message
    metrics = json.loads((tmp_path / "run/metrics.json").read_text())
    sm = metrics["scene_model"]
    assert sm["heldout_psnr"] > 18  # 60 steps only; the fast preset reaches 26+ (see notes)
    truth = sm["truth"]
    assert truth["objects_found"] == truth["objects_true"] == 3
    assert truth["rand"] > 0.6 and truth["query_accuracy"] == 1.0
    assert (tmp_path / "run/model/scene.png").stat().st_size > 10_000
    model = SceneModel.load(tmp_path / "run/model")
    assert sorted(o.label for o in model.objects) == ["clothes iron", "jigsaw", "shelf"]
    assert model.pca is not None and model.grouping is not None
    assert "sim_truth" in model.meta
    target = run.runtime.services["scene_model"]
    assert {o.name for o in target.objects} == {o.name for o in model.objects}


def test_query_resolves_phrasings_and_fails_listing_the_objects(write, tmp_path):
    path = write(
        "q.yaml",
        """
        mission: q
        world: {backend: sim, scene: shoe_rack}
        tree:
          sequence:
            children:
              - oracle_model: {}
              - query: {text: "a shoe rack", result: "{rack}"}
              - check: {key: rack.name, op: "==", value: shoe_rack}
              - query: {text: "the shoe", result: "{shoe}"}
              - check: {key: shoe.name, op: "==", value: shoe}
              - inverter:
                  child: {query: {name: banana, text: "a banana"}}
        """,
    )
    result, _run = run_mission(path, out=tmp_path / "run")
    assert result.exit_code == 0, result.message
    events = [json.loads(x) for x in (tmp_path / "run/events.jsonl").read_text().splitlines()]
    failed = [e for e in events if e["event"] == "query_failed"]
    assert failed and "known objects: jigsaw, shoe, shoe rack" in failed[0]["reason"]
