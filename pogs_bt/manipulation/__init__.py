"""The manipulation layer: the algorithms behind the manipulation behaviours, with no
py_trees, no blackboard and no simulator truth. Planners and controllers here take
their inputs explicitly (the robot, the motion planner, poses and points read by the
behaviour, callables for what must be read when a step starts) and give back jobs,
steps and plain results: grasp planning and its sequence (:mod:`.grasping`,
:mod:`.grasp_sequence`), the wrist camera's looks (:mod:`.looks`), placing
(:mod:`.placing`), tool servoing (:mod:`.tool_servo`, :mod:`.marker_watch`). A
behaviour over them stays thin, like BehaviorTree.CPP's ``StatefulActionNode``: on
start it resolves its parameters and asks the planner for a job, while running it polls
the job, when halted it cancels it, and at the end it records the result.
"""
