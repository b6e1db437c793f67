mission: tool_servo
description: >
  The paper's tool servoing (Table II): grasp the drill, then hold its tip over the
  ArUco marker on the platform while the human moves the platform (tier 1: in the
  plane; tier 2: lifted and tilted) and turns the drill in the gripper by 15 and 30
  degrees both ways. The tracked drill pose corrects for the turns; online ruckig
  keeps every motion within limits. metrics.json gets each recovery time.
params:
  tier: 1
  model: oracle      # "oracle": the true meshes (fast); "": scan and train here
  turn: 15
  turns: 1           # pairs of turns (clockwise, then back); for statistics, e.g. 12
  duration: 40       # s of servoing: at least 15 + 16 x turns (each turn takes ~0.8 s, then 7 s)
world: {backend: sim, scene: drill_servo}
robot:
  safety:
    # the servo swings the tool back fast after a turn: the arm's rated TCP speed, not the
    # default 0.5 m/s, which slows recoveries (bench/RESULTS.md, "Servoing under the gate")
    max_tcp_speed: 1.0
executive: {rate_hz: 20, max_duration_s: 600}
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
            - sequence:
                name: scan_and_train
                children:
                  - scan: {n_views: 20, dataset: "{dataset}"}
                  - move_joints: {name: back_home, pose: home}
                  - train: {dataset: "{dataset}", steps: 300}
      - track: {name: start_tracking, rate_hz: 5, objects: [drill], iterations: 10}
      - grasp: {name: pick_drill, object: drill, lift: 0.15, candidates: 10}
      - parallel:
          name: servo_while_perturbed
          policy: all
          children:
            - servo:
                name: hold_tip_on_marker
                tool: drill
                tip: [0.17, 0.0, 0.075]
                axis: [1.0, 0.0, 0.0]
                direction: [1.0, 0.0, 0.0]
                offset: [-0.05, 0.0, 0.30]  # high enough that a 30-degree turn keeps the drill out of the table
                duration_s: "${duration}"
            - sequence:
                name: human
                children:
                  - wait: {duration: 6}
                  - human_move_target: {name: move_target, tier: "${tier}"}
                  - wait: {duration: 7}
                  - repeat:
                      name: turns
                      count: "${turns}"
                      child:
                        sequence:
                          name: turn_pair
                          children:
                            - human_turn_tool: {name: turn_cw, angle_deg: "${turn}"}
                            - wait: {duration: 7}
                            - human_turn_tool: {name: turn_ccw, angle_deg: "-${turn}"}
                            - wait: {duration: 7}
      - track: {name: stop_tracking, action: stop}
