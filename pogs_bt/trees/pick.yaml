subtree: pick
description: >
  Grasp an object whose tracked pose may be wrong. First make sure it is tracked
  (recover_tracking: search, then rescan), then grasp it. When the grasp's candidates
  close on nothing, grasp tells the tracker the object is not where it is tracked
  (it is marked lost and that place is not searched again for a while), and the whole
  is tried again: the retry searches instead of grasping the same air twice. The grasp
  first looks with the wrist camera from above; not seeing the object there says the
  same before any close, and seeing it far off plans the grasps there and looks again.
params:
  object: {description: "Object name, e.g. the query result's name."}
  attempts: {default: 3, description: "Track-then-grasp attempts."}
  masks: {default: auto, description: "Mask source of a rescan (see recover_tracking)."}
  candidates: {default: 6, description: "Grasp candidates per attempt."}
  look: {default: true, description: "Look with the wrist camera before the first candidate."}
  relooks: {default: 1, description: "Looks again from above where the first look saw it far off."}
tree:
  retry:
    name: pick_attempts
    attempts: "${attempts}"
    child:
      sequence:
        name: tracked_then_grasp
        children:
          - subtree: {file: recover_tracking, name: ensure_tracked, args: {object: "${object}", masks: "${masks}"}}
          - grasp: {name: grasp, object: "${object}", candidates: "${candidates}", look: "${look}", relooks: "${relooks}"}
