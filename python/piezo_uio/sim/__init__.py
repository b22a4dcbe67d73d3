"""Simulation: the lab simulator, the paper's scenarios and the demo."""
