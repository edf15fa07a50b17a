"""WPMEC schedulers: MURAL device scheduling (alpha*, tau*), Distral multi-task soft Q-learning, baselines, training, experiments, the device-scheduler and policy nodes and the wpmec command."""
