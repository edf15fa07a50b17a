"""Training and evaluating the learned UAV sides (MURAL, TEAM, SCR) on one shared loop.

- ``train.py``       the loop (Algorithm 1 with Algorithm 2's alternation in every slot): collect,
                     store, update, validate, log; an algorithm supplies its networks, learner and
                     reward (``algorithms.AlgorithmSpec.learner``)
- ``card.py``        convergence, weights digest, versions, the reproducing command, the curve
- ``evaluate.py``    a trained policy against random and greedy on held-out seeds
"""
