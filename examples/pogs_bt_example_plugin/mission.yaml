mission: example_plugin_demo
description: Uses the example plugin's `countdown` action and `is_even` condition.
plugins: [pogs_bt_example_plugin]
world: {backend: empty}
params: {start: 4}
tree:
  sequence:
    name: main
    children:
      - countdown: {start: "${start}", result: "{ticks}"}
      - is_even: {key: ticks}
      - log: {message: "counted {ticks} ticks"}
