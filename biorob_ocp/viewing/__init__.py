"""Viewing plans: the 3-D animation and the HTML report, self-contained files that open offline."""
