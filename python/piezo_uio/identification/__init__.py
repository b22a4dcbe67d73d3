"""Model identification from calibration logs: step fits, compliance, dynamics selection, hysteresis
fit, the report, and the recommended excitation profiles."""
