"""Time parameterizations of a task's path: the paper's filtered cubic, Ruckig, TOPPRA and the
shaped baseline (Ruckig with a ZVD input shaper)."""
