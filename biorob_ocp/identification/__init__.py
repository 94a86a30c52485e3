"""Identifying the arm from its logs, and designing the experiment that makes the logs."""
