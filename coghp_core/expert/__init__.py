"""Locomotion experts: the online SAC agent OGBench trains for its ant, and the frozen actor that
drives antmaze dataset generation (sac -> replay -> locomotion env -> train_expert -> policy)."""
