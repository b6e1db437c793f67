mission: track_demo
description: >
  Persistent object tracking in the simulator: load a scene model (or scan and train
  one), start tracking from the static camera, then the scripted human moves every
  movable object (tier 2: anywhere on the table, any yaw) while the tracker follows;
  a lost object is re-localised. The run directory gets tracking.png (true vs tracked
  position and yaw per object, losses marked), tracking.jsonl and the metrics.
params:
  scene: iron_shelf
  model: ""          # a model folder from scan_and_train; empty: scan and train here
  tier: 2
  views: 20
  steps: 300
  watch_s: 12
world: {backend: sim, scene: "${scene}"}
executive: {rate_hz: 20, max_duration_s: 900}
tree:
  sequence:
    name: main
    children:
      - selector:
          name: scene_model
          memory: true
          children:
            - guard:
                name: saved
                condition: {check: {key: model_dir, op: truthy}}
                child: {load_model: {directory: "{model_dir}"}}
            - sequence:
                name: scan_and_train
                children:
                  - move_joints: {name: home, pose: home}
                  - scan: {n_views: "${views}", dataset: "{dataset}"}
                  - train: {dataset: "{dataset}", steps: "${steps}"}
      - move_joints: {name: out_of_view, pose: home}
      - track: {name: start_tracking, rate_hz: 5, iterations: 10}
      - human_perturb: {name: human, tier: "${tier}"}
      - wait: {name: watch, duration: "${watch_s}"}
      - selector:
          name: all_found
          memory: true
          children:
            - tracking_ok: {name: iron_ok, object: clothes_iron, allow_uncertain: true}
            - relocalize: {name: search, attempts: 3}
      - track: {name: stop_tracking, action: stop}
blackboard:
  model_dir: "${model}"
