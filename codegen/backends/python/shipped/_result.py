"""The result of a closed-loop run: the same file in every package and in nhcodegen.

nhcodegen copies this module verbatim into each package as ``_result.py``; the package's
``simulate`` returns a :class:`SimResult`, and ``codegen.load_result`` (a saved run read
back) returns one of this very class too. It holds no package state (the model's name is
an argument), so nhcodegen imports it as it is. Needs only numpy.
"""

from __future__ import annotations

from typing import Any

import numpy as np


class SimResult(dict):
    """The arrays of a run by name: ``t``, the blocks of x (``q``, ``v``, ``theta_hat``,
    ``e_w``), the blocks of y (``Z``, ``u``, ``tau``, ``V``) and ``disturbance``, ``theta``,
    ``p``, ``sampled`` (a run read back by ``codegen.load_result`` has ``meta``, what was
    saved beside the arrays, instead of the last four). Every key is also an attribute.

    Parameters
    ----------
    *args, **arrays
        As for :class:`dict`.
    model : str, optional
        The model's name, shown by ``repr`` (keyword only).
    """

    def __init__(self, *args: Any, model: str = "", **arrays: Any) -> None:
        super().__init__(*args, **arrays)
        self._model = str(model)

    @property
    def model(self) -> str:
        """The model's name (empty when unknown)."""
        return self.__dict__.get("_model", "")

    def __getattr__(self, key: str) -> Any:
        try:
            return self[key]
        except KeyError:  # hasattr, copy and pickle ask for attributes that are not keys
            raise AttributeError(key) from None

    def __repr__(self) -> str:
        t = self.get("t")
        n, end = 0, 0.0
        if isinstance(t, np.ndarray) and t.ndim == 1 and t.size:
            n, end = t.size, float(t[-1])
        return (f"SimResult({self.model or '?'}, {n} samples, "
                f"t = {end:g} s; keys: {', '.join(self)})")


__all__ = ["SimResult"]
