"""Run storage: atomic writes (``atomic``), the schema of every tidy table (``schema``), run directories and their
provenance (``rundir``), safe loading of weights and arrays (``blobs``), and gathering many run directories into one
table per kind (``gather``).  It sits below every layer that produces results, since training, the protocol and the
planner all write run directories; it imports only the settings (``risjam.scenario``) and ``risjam.errors``."""
