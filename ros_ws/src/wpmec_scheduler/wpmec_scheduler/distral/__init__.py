"""MURAL's UAV side: Distral multi-task soft Q-learning (model.md section 7), CleanRL style.

One idea per file, read in this order:

- ``config.py``       the hyperparameters (one validated dataclass, one line of doc per field)
- ``observation.py``  the egocentric per-UAV observation, independent of M and of the AP count
- ``networks.py``     the per-UAV soft Q networks (one ensemble) and the shared policy pi0
- ``agent.py``        Distral's formulas (soft value, Boltzmann task policy), losses, targets
- ``replay.py``       the replay buffer of joint transitions
- ``policy.py``       ``MuralPolicy``: the trained networks as a ``UavPolicy``
- ``model_io.py``     the model directory (weights.pt + card.json), loaded safely
- ``learned.py``      what the shared training loop (``learning/train.py``) needs of MURAL

and the switches beyond the paper that need a file of their own: ``credit.py`` (the difference
reward), ``guide.py`` (guided exploration), ``prior.py`` (the one-step model prior).

"""
