"""Verification of a motion in closed loop: every limit checked on a simulated run, on the
nominal plant or on Monte-Carlo plants."""
