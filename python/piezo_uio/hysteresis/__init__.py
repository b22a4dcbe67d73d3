"""The hysteresis operators of docs/hysteresis.md in numpy: the Python twins of the C++ front end and
the source of truth it is compared with (1e-10 over 1e5 samples), used by identification and the lab
simulator. Units: u in V, outputs in um. The parameters they run are those of the model file
(:mod:`piezo_uio.model.hysteresis_params`).

* :mod:`~piezo_uio.hysteresis.play`: play outputs, :class:`PIOperator`, :class:`APIOperator`;
* :mod:`~piezo_uio.hysteresis.preisach`: relays on the triangle, :class:`PreisachOperator`;
* :mod:`~piezo_uio.hysteresis.everett`: the Everett function, the turning-point memory, the regressor
  columns of a fit, :class:`EverettOperator`;
* :mod:`~piezo_uio.hysteresis.creep`: :class:`CreepOperator` (a hysteresis operator followed by the
  creep modes);
* :mod:`~piezo_uio.hysteresis.front_end`: :func:`build_operator` (the right operator for a parameter
  object or a model-file entry), :class:`FrontEnd` (the four operators of a model,
  ``run(U (N, 2)) -> g (N, 4)`` in TRANSFERS order) and :func:`front_end` (a model's).

Every operator keeps its state between ``run`` calls (``reset`` back to rest) and is vectorised over
the samples, exactly (not an approximation). A non-finite u[k] holds every operator (plays, relays, the
polynomial's last value); the creep modes keep running on the held h.
"""
