"""The world around the arm: the obstacles of the cell, the arm's collision shapes, exact distances
(coal), the smooth distances the OCP keeps, and collision-free joint paths (OMPL)."""
