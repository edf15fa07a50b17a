"""Non-learning and learned UAV-side baselines (model.md section 8), one module each."""
