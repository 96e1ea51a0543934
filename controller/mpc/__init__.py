"""The online MPC: the paper's FTOCP as data (problem), the fast SQP/HPIPM solver and its
generated C (solver, codegen), the plain IPOPT baseline, the raceline reference it tracks and
the background thread that publishes the last valid plan (worker)."""
