"""Learning the limb's pose from the readings: Algorithm 1's data collection (`collection`), the
dataset format (`dataset`) and the paper's MLP with its checkpoints (`network`)."""
