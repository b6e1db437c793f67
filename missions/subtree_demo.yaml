mission: subtree_demo
description: >
  Subtrees with arguments, namespaces and remapping: the same flaky step is
  included twice; each counts attempts in its own namespace, and the second
  remaps its counter to the mission's `second_attempts`. A guard stops a
  waiting loop as soon as a blackboard flag drops.
params:
  first_failures: 1
  second_failures: 2
world: {backend: empty}
executive: {rate_hz: 10, max_duration_s: 120}
blackboard:
  healthy: true
  second_attempts: 0
tree:
  sequence:
    name: main
    children:
      - retry:
          name: first
          attempts: 3
          child: {subtree: {file: flaky_step, name: step_a, args: {failures: "${first_failures}", label: A}}}
      - retry:
          name: second
          attempts: 5
          child:
            subtree:
              file: flaky_step
              name: step_b
              args: {failures: "${second_failures}", label: B}
              remap: {attempts: "{second_attempts}"}
      - check: {name: b_took_three, key: second_attempts, op: "==", value: 3}
      - parallel:
          name: watch_and_work
          policy: one
          children:
            - sequence:
                name: drop_flag_later
                children:
                  - wait: {duration: 2.0}
                  - set: {key: healthy, value: false}
                  - wait: {duration: 100.0}
            - inverter:
                name: expect_guard_to_stop_work
                child:
                  guard:
                    name: while_healthy
                    condition: {check: {key: healthy, op: truthy}}
                    child: {wait: {name: long_work, duration: 60.0}}
      - log: {message: "guard halted the long work once 'healthy' dropped; A used {/step_a/attempts} attempts, B {second_attempts}"}
