"""The robot cell: a Franka Panda in PyBullet that builds the model it sees (docs/robot.md).

* :mod:`.scale` the one physical scale (metres per library unit) and the units that follow from it;
* :mod:`.panda` the arm: loading, joint control, null-space IK in a kinematic twin;
* :mod:`.motion` top grasps from a brick's footprint, Cartesian waypoints, joint paths;
* :mod:`.params` the cell's layout and settings (:class:`~.params.CellParams`);
* :mod:`.cell` the steppable :class:`~.cell.Cell` (Detection Area, Brick Library tray, Assembly Area):
  one instruction per :meth:`~.cell.Cell.forward`, a frame callback per control tick, saved states;
* :mod:`.execute` one step: find, plan, pick, carry, place, release, settle, judge;
* :mod:`.order` the build order: a linear extension of the instructions' DAG the hand can execute;
* :mod:`.verdict` per-step verdicts and the causes of failure;
* :mod:`.assemble` headless assembly of scenes and datasets and its report (``neural-assembler assemble``).
"""
