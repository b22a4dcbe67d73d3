"""The model: transfer and index conventions, the model file and its hysteresis sections (parsed once,
into a typed ``Model``), the realisation of D(s) and the built-in paper model."""

from piezo_uio.model.model import TRANSFERS, Model, PIParams, Transfer, load_model

__all__ = ["TRANSFERS", "Model", "PIParams", "Transfer", "load_model"]
