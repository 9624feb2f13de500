"""Many solves: convergence, adaptivity, sweeps, the reproduction of Jop (2008), the Coulomb limit,
the hard cases."""
