"""Model identification from the six calibration logs, in the order the data flows: ``checks`` (what
each log must be), ``compliance`` (s_p from the pushes), ``steps`` (D(s) fits of one step),
``selection`` (order and estimator, invertible in discrete time), ``hysteresis_fit`` (Gamma, every
class, chosen by held-out error), ``identify`` (the pipeline), ``report`` and ``figures``; besides,
``excitation`` (the recommended calibration profiles) and ``pi_fit`` (a single classical PI fit)."""
