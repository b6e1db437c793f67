mission: object_reset
description: >
  The paper's sequential object reset (Table I): scan and train once, then loop until
  a step fails or N resets are done: the human perturbs the scene (tier from a
  parameter), the robot waits until nothing moves, finds the pick object by language,
  grasps it, finds the place object, places it there aligned, looks at it
  with the wrist camera, verifies the placement from tracking, and puts the object back on the table. Tasks: jigsaw -> shelf (scene
  jigsaw_shelf), clothes iron -> shelf (iron_shelf), shoe -> shoe rack (shoe_rack).
params:
  scene: jigsaw_shelf
  pick: jigsaw
  place: shelf
  tier: 1
  resets: 10
  views: 20
  steps: 300
  masks: auto        # the scan's mask source: auto is the simulator's detector, tabletop on a real cell
  rate_hz: 2
  model: ""          # a saved model folder; "oracle": true meshes (tests); "": scan + train
world: {backend: sim, scene: "${scene}"}
executive: {rate_hz: 20, max_duration_s: 3600}
blackboard:
  model_dir: "${model}"
tree:
  sequence:
    name: main
    children:
      - gripper: {name: open, action: open}
      - move_joints: {name: home, pose: home}
      - selector:
          name: scene_model
          memory: true
          children:
            - guard:
                name: oracle
                condition: {check: {key: model_dir, op: "==", value: oracle}}
                child: {oracle_model: {}}
            - guard:
                name: saved
                condition: {check: {key: model_dir, op: truthy}}
                child: {load_model: {directory: "{model_dir}"}}
            - sequence:
                name: scan_and_train
                children:
                  - scan: {n_views: "${views}", masks: "${masks}", dataset: "{dataset}"}
                  - move_joints: {name: back_home, pose: home}
                  - train: {dataset: "{dataset}", steps: "${steps}"}
      - track: {name: start_tracking, rate_hz: "${rate_hz}", iterations: 6}
      - repeat:
          name: resets
          count: "${resets}"
          child:
            sequence:
              name: reset_cycle
              children:
                - human_perturb: {name: human, tier: "${tier}"}
                - wait_until_still: {name: settle, still_s: 1.5}
                - query: {name: find_pick, text: "${pick}", result: "{pick_obj}"}
                - subtree: {file: pick, name: pick, args: {object: "{pick_obj.name}", masks: "${masks}"}}
                - query: {name: find_place, text: "${place}", result: "{place_obj}"}
                - retry:
                    name: place_retry
                    attempts: 2
                    child: {place: {name: place, onto: "{place_obj.name}"}}
                - move_joints: {name: clear_view, pose: home}
                - force_success:  # unconfirmed there, verify judges on the static camera
                    name: look_placed
                    child:
                      look:
                        name: look_close
                        object: "{pick_obj.name}"
                        max_move: 0.06  # from where it was put down (limits_from), m
                        max_turn_deg: 30
                        limits_from: placed
                - verify: {name: check_place, settle_s: 0, tolerance: 0.04}
                - subtree: {file: reset_object, name: reset, args: {object: "{pick_obj.name}", masks: "${masks}"}}
                - move_joints: {name: home_again, pose: home}
                - set: {name: count, key: resets_done, value: 1, mode: add}
      - track: {name: stop_tracking, action: stop}
