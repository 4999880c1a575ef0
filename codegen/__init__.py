"""nhcodegen: from a model spec of a nonholonomic mechanical system to a verified adaptive
robust controller, following *Adaptive Robust Stabilization of Dynamic Nonholonomic Chained
Systems* (J. Robotic Systems, 2001).

Public API: :func:`list_models`, :func:`load_model`, :func:`derive`.
"""

from codegen.errors import CodegenError, ExpressionError, PropertyError, SpecError
from codegen.model.derive import Derivation, derive
from codegen.spec.reader import ModelSpec, list_models, load_model

__version__ = "0.1.0"

__all__ = ["Derivation", "ModelSpec", "CodegenError", "ExpressionError", "PropertyError",
           "SpecError", "derive", "list_models", "load_model", "__version__"]
