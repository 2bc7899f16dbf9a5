"""Learning the limb's pose from the readings: Algorithm 1's data collection (`collection`), the
dataset format (`dataset`), the paper's MLP with its checkpoints (`network`), its training
(`training`) and the estimator choice a trial runs (`estimators`)."""
