"""Observer design: the methods (uio / inverse / kalman), the observer file, the design report.

``design`` (the entry point, :func:`~piezo_uio.observer.design.design_observer`) -> ``structure`` (C BF,
invariant zeros, detectability), ``force_filter`` (Eq. 12), ``methods`` (the runtime form of each
method), ``figures`` (the report's numbers), ``advice`` (what works after a refusal); ``file`` (the
:class:`~piezo_uio.observer.file.Observer` and its JSON format), ``report`` (the report as text),
``smoother`` (the Kalman model of ``estimate --smooth``)."""
