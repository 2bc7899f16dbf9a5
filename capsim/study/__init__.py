"""Many trials: the paper's evaluation with its report and figures (`evaluation`)."""
