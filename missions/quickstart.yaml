mission: quickstart
description: >
  A short object reset, start to finish, on a laptop CPU in about five minutes: the
  wrist camera scans the table, one job trains the scene model (splat, features,
  grouping, objects), tracking starts, then (once; --set resets=3 for more) the
  scripted human moves things,
  the robot finds "the clothes iron" by language, grasps it, puts it on the shelf,
  checks the placement by tracking, and puts it back. `pogs-bt report RUN_DIR` prints
  the results table; the run directory has the model picture and the tracking plot.
params:
  resets: 1
  tier: 1
  views: 16
  steps: 250
  masks: auto        # the scan's mask source: auto is the simulator's detector, tabletop on a real cell
world: {backend: sim, scene: iron_shelf}
executive: {rate_hz: 20, max_duration_s: 1800}
tree:
  sequence:
    name: main
    children:
      - gripper: {name: open, action: open}
      - move_joints: {name: home, pose: home}
      - scan: {name: scan, n_views: "${views}", masks: "${masks}", dataset: "{dataset}"}
      - move_joints: {name: back_home, pose: home}
      - train: {name: train, dataset: "{dataset}", steps: "${steps}", grouping_steps: 200}
      - track: {name: start_tracking, rate_hz: 3, iterations: 6}
      - repeat:
          name: resets
          count: "${resets}"
          child:
            sequence:
              name: reset_cycle
              children:
                - human_perturb: {name: human, tier: "${tier}"}
                - wait_until_still: {name: settle, still_s: 1.5}
                - query: {name: find_iron, text: the clothes iron, result: "{pick}"}
                - subtree: {file: pick, name: pick, args: {object: "{pick.name}", masks: "${masks}"}}
                - query: {name: find_shelf, text: the shelf, result: "{dest}"}
                - place: {name: place, onto: "{dest.name}"}
                - move_joints: {name: clear_view, pose: home}
                - force_success:  # unconfirmed there, verify judges on the static camera
                    name: look_placed
                    child:
                      look:
                        name: look_close
                        object: "{pick.name}"
                        max_move: 0.06  # from where it was put down (limits_from), m
                        max_turn_deg: 30
                        limits_from: placed
                - verify: {name: check, settle_s: 0, tolerance: 0.05}
                - subtree: {file: reset_object, name: put_back, args: {object: "{pick.name}", masks: "${masks}"}}
                - move_joints: {name: home_again, pose: home}
      - track: {name: stop_tracking, action: stop}
