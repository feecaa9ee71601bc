"""Orchestration: ``reproduce-all`` (``reproduce``), sweeps over scenario keys and hyperparameters (``sweep``), the
executors that run jobs on a local pool or Ray (``executors``), and the glue that reads a results directory and draws
its figures (``plot``)."""
