subtree: recover_tracking
description: >
  Make sure an object is tracked before acting on it: if it is not, ask the tracker
  to search for it (re-localise) in the tracking camera; if that fails, take the wrist
  camera to a few views over the table and search there (look_around: close views of
  an object the static camera sees end-on or half hidden); if that fails too, rescan
  the scene, retrain the model and restart tracking; give up after the budget (the
  retry around the whole).
params:
  object: {description: "Object name, e.g. the query result's name."}
  searches: {default: 3, description: "Re-localisation attempts before looking around."}
  look_views: {default: 6, description: "Wrist-camera views to search before rescanning."}
  rescans: {default: 1, description: "Rescan-and-retrain attempts before giving up."}
  views: {default: 16, description: "Views of a rescan."}
  steps: {default: 200, description: "Splat steps of a retrain."}
  masks: {default: auto, description: "The rescan's mask source (scan's masks: the mission's)."}
tree:
  selector:
    name: tracked_or_recovered
    memory: true
    children:
      - tracking_ok: {name: already_tracked, object: "${object}", allow_uncertain: true}
      - relocalize: {name: search, objects: ["${object}"], attempts: "${searches}"}
      - look_around: {name: look, objects: ["${object}"], views: "${look_views}"}
      - retry:
          name: rescan_budget
          attempts: "${rescans}"
          child:
            sequence:
              name: rescan_and_retrain
              children:
                - track: {name: pause_tracking, action: stop}
                - move_joints: {name: home, pose: home}
                - scan: {name: rescan, n_views: "${views}", masks: "${masks}", dataset: "{dataset}"}
                - move_joints: {name: back_home, pose: home}
                - train: {name: retrain, dataset: "{dataset}", steps: "${steps}"}
                - track: {name: restart_tracking}
                - tracking_ok: {name: now_tracked, object: "${object}", allow_uncertain: true}
