"""Many trials: the paper's evaluation (`evaluation`) with its table and figures (`report`), and
sweeps of it over a grid on Ray (`sweeps`, reported by `sweep_report`)."""
