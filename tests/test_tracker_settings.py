"""Every tracker setting is reachable from a mission (``track: {settings: ...}``),
validated with located errors, documented once, and reaches the tracker."""

from __future__ import annotations

import dataclasses

import pytest

from pogs_bt.behaviors.tracker_settings import TrackerSettings, tracker_config
from pogs_bt.cli import main
from pogs_bt.perception.tracking.config import TrackerConfig, setting_docs
from pogs_bt.runner import run_mission


def test_every_setting_has_a_description_and_the_missions_model_has_them_all():
    fields = [f.name for f in dataclasses.fields(TrackerConfig)]
    docs = setting_docs()
    assert set(docs) == set(fields) and all(len(d) > 10 for d in docs.values())
    assert list(TrackerSettings.model_fields) == fields
    for f in dataclasses.fields(TrackerConfig):  # one default per setting
        assert TrackerSettings.model_fields[f.name].default == f.default


def test_settings_given_override_the_defaults_and_the_shortcuts_override_nothing_else():
    cfg = tracker_config(TrackerSettings(catch_up_iterations=3), iterations=5, width=None)
    assert (cfg.catch_up_iterations, cfg.iterations, cfg.width) == (3, 5, 160)
    assert tracker_config(None) == TrackerConfig()


def test_wrong_settings_are_located_at_their_own_keys(write, capsys):
    path = write(
        "m.yaml",
        """
        mission: settings
        world: {backend: sim, scene: iron_shelf}
        tree:
          sequence:
            children:
              - track:
                  settings:
                    catch_up_iteration: 3
                    hold_still: maybe
                    iterations: 1000
              - track: {iterations: 4, settings: {iterations: 5}}
        """,
    )
    assert main(["validate", str(path)]) == 2
    err = capsys.readouterr().err
    assert "m.yaml:8:13: [sequence/track] unknown key 'settings.catch_up_iteration'" in err
    assert "did you mean 'catch_up_iterations'" in err
    assert "m.yaml:9:25: [sequence/track] settings.hold_still: Input should be a valid bool" in err
    assert "m.yaml:10:25: [sequence/track] settings.iterations: Input should be less than" in err
    assert "'track': iterations is given twice: here and in settings" in err
    assert "Traceback" not in err


@pytest.mark.parametrize(
    ("key", "value"),
    [("relocalize_shift", ".nan"), ("relocalize_shift", "-1"), ("relocalize_iterations", "1e9")],
)
def test_a_setting_out_of_range_or_not_finite_is_refused(write, capsys, key, value):
    path = write(
        "m.yaml",
        f"""
        mission: settings
        world: {{backend: sim, scene: iron_shelf}}
        tree: {{track: {{settings: {{{key}: {value}, lost_after: 2}}}}}}
        """,
    )
    assert main(["validate", str(path)]) == 2
    assert f"settings.{key}" in capsys.readouterr().err


def test_a_missions_settings_reach_the_running_tracker(write):
    path = write(
        "m.yaml",
        """
        mission: settings
        world: {backend: sim, scene: iron_shelf, depth: sensor, resolution_scale: 0.5}
        executive: {rate_hz: 20, max_duration_s: 5}
        tree:
          sequence:
            children:
              - oracle_model: {}
              - track:
                  rate_hz: 5
                  objects: [clothes_iron]
                  iterations: 2
                  settings: {width: 80, hold_still: false, turn_search_deg: [15, 30]}
              - wait: {duration: 0.3}
        """,
    )
    result, run = run_mission(path, record=False)
    assert result.exit_code == 0, result.message
    cfg = run.runtime.services["tracking"].tracker.cfg
    assert (cfg.iterations, cfg.width, cfg.hold_still) == (2, 80, False)
    assert cfg.turn_search_deg == (15.0, 30.0) and cfg.lost_after == TrackerConfig.lost_after
