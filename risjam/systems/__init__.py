"""What flies the test protocol: the learned systems (the TD3/DDPG seed ensembles ``td3`` with their replay buffer
``replay``, and the training loop ``training``), the model-based planner Baseline 3 (``planner``), the per-slot phase
solvers (``dinkelbach`` and its numba kernel), the non-learning reference flights (``references``), the registry that
names every system and builds its flight policy and phase solver (``registry``), and the run directories of the
systems that are not trained (``untrained``)."""
