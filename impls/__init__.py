"""Who renders: the Renderer protocol (``rastray.impls.base``) and one package per renderer."""
from .base import AOVS, Capabilities, Frame, Renderer, RenderError, Settings, get, names, register

__all__ = ["AOVS", "Capabilities", "Frame", "Renderer", "RenderError", "Settings", "get", "names",
           "register"]
