"""Estimation over log files: estimate and smooth, their summaries and plots, the process pool, signals.

``estimate`` (one log, many logs) and ``smooth`` (the offline smoother) share ``summary`` (errors, voltage
range, invalid samples, plot series, the summary JSON and console line) and ``outputs`` (the option
check and the generated names); ``stages`` (reader and writer threads), ``pool`` (``--jobs`` workers),
``signals`` (SIGINT / SIGTERM / SIGHUP)."""
