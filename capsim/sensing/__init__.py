"""The sensor model, without MuJoCo: the field solver and its meshes, the paper's electrode layout,
the covers and the touch-sense circuit, the fast path and its fit, the Teensy readout, and the
information ceiling of what the six readings carry."""
