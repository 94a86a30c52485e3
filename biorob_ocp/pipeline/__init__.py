"""The jobs the command line runs, each a step above the planner and the verifier: a plan handed
over only once it verifies, ``check``, ``compare`` and ``robustness``, each writing its output
folder whole."""
