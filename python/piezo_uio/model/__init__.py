"""The model: transfer and index conventions, the model file and its hysteresis sections (parsed once,
into a typed ``Model``), the realisation of D(s) and the built-in paper model."""

from piezo_uio.model.conventions import TRANSFERS
from piezo_uio.model.hysteresis_params import PIParams
from piezo_uio.model.loader import load_model
from piezo_uio.model.model import Model, Transfer

__all__ = ["TRANSFERS", "Model", "PIParams", "Transfer", "load_model"]
