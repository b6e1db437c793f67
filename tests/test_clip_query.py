"""CLIP queries: real loading and relevancy code with a small randomly initialised CLIP."""

from __future__ import annotations

import json

import numpy as np
import pytest

from pogs_bt.perception.clip_query import ClipModel, query_objects, relevancy


def test_relevancy_is_high_only_when_the_query_beats_every_negative():
    q = np.array([1.0, 0.0, 0.0])
    neg = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    imgs = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    r = relevancy(q, neg, imgs)
    assert r[0] > 0.99 and r[1] < 0.01


def _tiny_clip(path):
    import transformers  # a dev dependency: the real library, random-init weights

    chars = "abcdefghijklmnopqrstuvwxyz"
    vocab = {"<|startoftext|>": 0, "<|endoftext|>": 1}
    for c in chars:
        vocab[c] = len(vocab)
        vocab[c + "</w>"] = len(vocab)
    path.mkdir()
    (path / "vocab.json").write_text(json.dumps(vocab))
    (path / "merges.txt").write_text("#version: 0.2\n")
    tok = transformers.CLIPTokenizer(str(path / "vocab.json"), str(path / "merges.txt"))
    config = transformers.CLIPConfig(
        text_config={
            "vocab_size": len(vocab),
            "hidden_size": 32,
            "intermediate_size": 64,
            "num_hidden_layers": 2,
            "num_attention_heads": 2,
            "bos_token_id": 0,
            "eos_token_id": 1,
            "pad_token_id": 1,
        },
        vision_config={
            "hidden_size": 32,
            "intermediate_size": 64,
            "num_hidden_layers": 2,
            "num_attention_heads": 2,
            "image_size": 32,
            "patch_size": 8,
        },
        projection_dim=16,
    )
    transformers.CLIPModel(config).save_pretrained(path)
    tok.save_pretrained(path)
    return path


def test_clip_query_runs_end_to_end_on_object_crops(tmp_path):
    weights = _tiny_clip(tmp_path / "clip")
    clip = ClipModel.load(str(weights))
    assert clip.text(["the clothes iron", "a shoe"]).shape == (2, 16)

    from pogs_bt.clock import SimClock
    from pogs_bt.motion.config import RobotSettings
    from pogs_bt.sim.oracle_model import oracle_model
    from pogs_bt.sim.orbit import make_orbit_dataset
    from pogs_bt.sim.world import SimSettings, SimWorld

    world = SimWorld(RobotSettings(), SimClock(), SimSettings(scene="iron_shelf", depth="none"))
    model = oracle_model(world, per_object=400, table_points=500)
    make_orbit_dataset("iron_shelf", tmp_path / "ds", n_views=4, width=160, height=90, depth="true")
    model.meta["dataset"] = str(tmp_path / "ds")
    name, score = query_objects(model, "the clothes iron", threshold=0.0, weights=str(weights))
    assert name in {o.name for o in model.objects} and 0.0 <= score <= 1.0
    from pogs_bt.perception.language import NoMatch

    with pytest.raises(NoMatch, match="known objects"):
        query_objects(model, "the clothes iron", threshold=1.01, weights=str(weights))


def test_clip_without_weights_says_how_to_get_them(tmp_path):
    import transformers  # noqa: F401  the real loader is what says so

    with pytest.raises(FileNotFoundError, match="nothing is downloaded"):
        ClipModel.load(str(tmp_path / "absent"))
