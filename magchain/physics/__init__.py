"""Physics kernels: numbers or CasADi symbols in, fields and energies out. No solvers here."""
