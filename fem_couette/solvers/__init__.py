"""Newton and its continuation, primal-dual Newton, the centripetal pressure, the steady and the
transient solvers."""
