"""nhcodegen: from a model spec of a nonholonomic mechanical system to a verified adaptive
robust controller, following *Adaptive Robust Stabilization of Dynamic Nonholonomic Chained
Systems* (J. Robotic Systems, 2001).

Public API (the stages of the pipeline, each a function of the previous one's result):

- :func:`list_models`, :func:`load_model`: the spec (:mod:`codegen.spec`);
- :func:`derive`: the model derivation (7)-(22) with its checks (:mod:`codegen.model`);
- :func:`verify`: the derivation's checks, the law's and the closed loop's;
- :func:`generate`: law, CasADi functions, backends, compiled package (:mod:`codegen.pipeline`);
- :func:`simulate`, :func:`sweep`: the closed loop of a generated package (:mod:`codegen.tools`);
- :func:`load_result`: a saved run read back, the type a package's ``simulate`` returns.

Examples
--------
>>> import codegen
>>> "unicycle" in codegen.list_models()
True
>>> d = codegen.derive("unicycle")
>>> d.ok, d.chains
(True, [[1, 2]])
"""

from __future__ import annotations

from typing import Any

from codegen.errors import CodegenError, ExpressionError, PropertyError, SpecError
from codegen.model.derive import Derivation, derive
from codegen.spec.reader import ModelSpec, list_models, load_model

__version__ = "0.1.0"

# imported on first use: they pull in casadi, jinja2 and the backends
_LAZY = {"generate": "codegen.pipeline", "GenerateConfig": "codegen.pipeline",
         "DeriveOptions": "codegen.pipeline", "BuildOptions": "codegen.pipeline",
         "RuntimeOptions": "codegen.pipeline",
         "verify": "codegen.verification", "simulate": "codegen.tools.run",
         "sweep": "codegen.tools.sweep", "load_result": "codegen.tools.result_io"}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'codegen' has no attribute {name!r}")


__all__ = ["BuildOptions", "CodegenError", "Derivation", "DeriveOptions", "ExpressionError",
           "GenerateConfig", "ModelSpec", "PropertyError", "RuntimeOptions", "SpecError", "__version__", "derive", "generate", "list_models",
           "load_model", "load_result", "simulate", "sweep", "verify"]
