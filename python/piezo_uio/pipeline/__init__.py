"""Estimation over log files: estimate and smooth, their summaries and plots, the process pool, signals."""
