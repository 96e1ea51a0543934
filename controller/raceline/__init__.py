"""The offline minimum-lap-time raceline: the solver, its files and its cache."""
