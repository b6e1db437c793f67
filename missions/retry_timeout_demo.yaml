mission: retry_timeout_demo
description: >
  Generic behaviours only: a flaky step retried until it succeeds, a slow step
  cut off by a timeout and recovered by a fallback, and a loop repeated three
  times. Runs in simulated time, so it finishes at once on any machine.
params:
  failures: 2
  attempts: 4
  slow_step_s: 5.0
  timeout_s: 1.0
world: {backend: empty}
executive: {rate_hz: 20, max_duration_s: 60}
blackboard:
  loops: 0
tree:
  sequence:
    name: main
    children:
      - log: {message: "starting: the flaky step fails ${failures} times, we allow ${attempts} attempts"}
      - retry:
          name: retry_flaky
          attempts: ${attempts}
          child:
            subtree: {file: flaky_step, name: flaky, args: {failures: "${failures}", label: flaky}}
      - selector:
          name: slow_or_fallback
          children:
            - timeout:
                name: limit_slow_step
                duration: ${timeout_s}
                child: {wait: {name: slow_step, duration: "${slow_step_s}"}}
            - log: {name: fallback, message: "slow step timed out; took the fallback", level: warning}
      - repeat:
          name: three_loops
          count: 3
          child:
            sequence:
              name: loop
              children:
                - wait: {duration: 0.5}
                - set: {name: count_loop, key: loops, value: 1, mode: add}
      - check: {name: looped_three_times, key: loops, op: "==", value: 3}
      - log: {name: done, message: "done after {loops} loops"}
