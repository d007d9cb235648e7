"""Where plans run: typed tasks, the one runner, and what runs it.

- :mod:`~service.execution.tasks`: what crosses a process boundary, typed (a plan, a batch item,
  a matrix row), built once from the request schemas with the server's caps applied;
- :mod:`~service.execution.planners`: what a task runs on (an uploaded terrain, or the region);
- :mod:`~service.execution.runner`: the runner, task → core → formatter → bytes, and the
  assembly of units' results into a batch or matrix body;
- :mod:`~service.execution.process`: the state of a planner process (its shared-memory terrains,
  the region, the warmed kernel) and the functions the pool calls in it;
- :mod:`~service.execution.pool`: the API's pool of planner processes, bounded;
- :mod:`~service.execution.local`: a job's or a synchronous batch's units on that pool;
- :mod:`~service.execution.queue`: the broker (dramatiq on Redis) and its actor, run by
  ``downwind-worker`` (:mod:`~service.execution.jobworker`).

The pool, the local runner and the actor all end in :func:`service.execution.runner.run`.
"""
