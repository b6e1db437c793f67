subtree: reset_object
description: >
  The second half of an object reset: pick the object up again from wherever it was
  placed and put it back on the table where the scan saw it. Grasp candidates are
  retried inside grasp; the whole is retried once more from a fresh grasp plan, after
  making sure the object is tracked (a grasp on air marks it lost: see pick).
params:
  object: {description: "Object name."}
  attempts: {default: 3, description: "Grasp-and-place attempts (as pick's)."}
  masks: {default: auto, description: "Mask source of a rescan (see recover_tracking)."}
tree:
  retry:
    name: reset_attempts
    attempts: "${attempts}"
    child:
      sequence:
        name: pick_and_put_back
        children:
          - subtree: {file: recover_tracking, name: ensure_tracked, args: {object: "${object}", masks: "${masks}"}}
          - grasp: {name: regrasp, object: "${object}"}
          - place: {name: put_back, onto: table}
