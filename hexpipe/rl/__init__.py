"""The learning: the DDPG networks and a trained actor (agent), the hyperparameters, TorchRL's DDPG pieces
(ddpg), the checkpoint, the training loop of one cell (train, ``hexpipe train``), its test paths
(evaluate) and path following with the best agent (follow)."""
