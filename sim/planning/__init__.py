"""Job-level planning: which unit lays which course, and in what order, to cut a ply's lead
time.

- :mod:`sim.planning.store`: :class:`PieceStore`, the job / transit / park pieces of the two
  units of a rail group and the collision blocks of their pairs (exact fast method, stored
  bit-packed; pairs whose swept boxes stay apart store nothing).
- :mod:`sim.planning.evaluate`: :class:`Plan`, :func:`compose` (the plan's matrix from the
  blocks), :func:`evaluate` (exact ``dp`` on the composed matrix).
- :mod:`sim.planning.blockwise`: :class:`BlockwiseEvaluator`, the exact makespan of a plan
  from its blocks without composing the matrix (O(block boundaries + stored cells)).
- :mod:`sim.planning.optimise`: default plan, lower bound, exact branch and bound for small
  instances, simulated annealing for whole plies; every reported plan re-solved exactly.
- :mod:`sim.planning.run`: ``sim plan RUN_DIR`` (writes ``planning/`` in the run directory).
"""
