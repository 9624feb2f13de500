"""Newton and its continuation, pseudo-transient continuation, primal-dual Newton, the centripetal pressure,
the non-local model's mixed solve, the steady and the transient solvers."""
