subtree: flaky_step
description: >
  A step that fails its first `failures` attempts, then succeeds: a stand-in for
  a real action (a grasp, a query) when demonstrating retries. Counts attempts in
  its own namespace; the caller may remap `attempts` to see the count.
params:
  failures: {default: 2, description: "How many attempts fail before one succeeds."}
  label: {default: step, description: "What the log lines call this step."}
tree:
  sequence:
    name: attempt
    children:
      - set: {name: count, key: attempts, value: 1, mode: add}
      - selector:
          name: succeed_or_fail
          children:
            - sequence:
                name: enough_attempts
                children:
                  - check: {name: past_failures, key: attempts, op: ">", value: "${failures}"}
                  - log: {name: ok, message: "${label}: attempt {attempts} succeeded"}
            - sequence:
                name: fail_this_time
                children:
                  - log: {name: oops, message: "${label}: attempt {attempts} failed", level: warning}
                  - fail: {message: "${label} failed on purpose"}
