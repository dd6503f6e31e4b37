"""The stack launcher: a description of the processes of a run, and the supervisor that
starts, watches and stops them (no ROS here: the nodes are separate processes).

* :mod:`.spec`: :class:`~.spec.StackSpec` (the validated options) and
  :func:`~.spec.processes` (the ordered :class:`~.spec.ProcessSpec` list);
* :mod:`.supervisor`: :class:`~.supervisor.Supervisor` (start in order, watch, stop with the
  recorder last, exit codes); :mod:`.groups`: process groups, shared with the test fixtures;
* :mod:`.summary`: the simulator's end-of-run summary; :mod:`.cli`: ``python -m
  formation_ctrl.launch run|node`` (scripts/run.sh, sim.sh, controller.sh, virtual_center.sh).
"""
