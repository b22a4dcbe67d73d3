"""``load_model``: a model from a file, or the built-in paper model (above both :mod:`piezo_uio.model.model`
and :mod:`piezo_uio.model.paper`, so that the paper model depends on the model and not back)."""

from __future__ import annotations

from piezo_uio.model.model import Model
from piezo_uio.model.paper import paper_model

__all__ = ["load_model"]


def load_model(spec) -> Model:
    """A model from a file path, or the built-in model for the string "paper" (a Model passes through).

    "paper" always means the built-in model; write ./paper to load a file of that name.
    """
    if isinstance(spec, Model):
        return spec
    if isinstance(spec, str) and spec == "paper":
        return paper_model()
    return Model.load(spec)
