"""The offline minimum-lap-time raceline: the solver (solve), its initial guess (warm_start), the
result (line), its files and its cache."""
