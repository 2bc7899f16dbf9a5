"""The sensor model, without MuJoCo: the field solver and its meshes, the paper's electrode layout,
the covers and the touch-sense circuit, the fast path and its fit, the Teensy readout, the
information ceiling of what the six readings carry, and the benchmark of the solver and the fast
path (`benchmark`)."""
