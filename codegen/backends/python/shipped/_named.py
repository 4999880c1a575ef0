"""The package's parameter vectors by name: the same file in every package.

nhcodegen copies this module verbatim into each package as ``_named.py``. ``params()``
returns the runtime parameter vector p (the order of ``P_NAMES``); :func:`named_params`
gives the same values as a dict by name. The physical parameters θ of the plant (the
spec's ``[parameters.unknown]``, order ``PHYSICAL_NAMES``) are taken by name or as a
vector by :func:`theta_vector` and checked against the physical region: each finite and
positive, the rules ``_rules.physical_rules`` that the plant FMU checks too. Needs only
numpy.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from . import _rules  # the rules on θ, the file beside this one
from ._runtime import _NAME, N_PHYS, P_NAMES, THETA_TRUE, _vec, metadata, params

#: the physical parameters θ in the order of the vector (the spec's [parameters.unknown])
PHYSICAL_NAMES: tuple[str, ...] = tuple(metadata["physical_names"])


def named_params(p: Any = None, **overrides: Any) -> dict[str, float]:
    """The runtime parameters p by name.

    Parameters
    ----------
    p : dict or array_like, optional
        As for ``params``: None the defaults, a dict by name or a vector of ``N_P``.
    **overrides : float
        Entries by name, applied last.

    Returns
    -------
    dict of str to float
        ``params(p, **overrides)`` keyed by ``P_NAMES``, in that order.

    Raises
    ------
    ValueError
        As ``params``: an unknown name or an entry that breaks a rule, named.
    """
    return dict(zip(P_NAMES, params(p, **overrides).tolist(), strict=True))


def theta_vector(theta: Any = None) -> np.ndarray:
    """The physical parameters θ as the checked vector of ``N_PHYS`` entries.

    Parameters
    ----------
    theta : dict or array_like, optional
        None: the spec's true values (``THETA_TRUE``); a dict by physical parameter name
        (``PHYSICAL_NAMES``; a name left out keeps its true value); or a vector.

    Returns
    -------
    numpy.ndarray
        A new float64 vector.

    Raises
    ------
    ValueError
        An unknown name, an entry that is no number, or one outside the physical region
        (not finite, or not positive: a negative mass), naming it, e.g.
        ``unicycle: theta.m: must be positive, got -1.0 [theta.positive]``.
    """
    if theta is None:
        th = THETA_TRUE.copy()
    elif isinstance(theta, Mapping):
        th = THETA_TRUE.copy()
        for key, val in theta.items():
            if key not in PHYSICAL_NAMES:
                raise ValueError(f"{_NAME}: unknown physical parameter {key!r}; known: "
                                 f"{', '.join(PHYSICAL_NAMES)}")
            try:
                if isinstance(val, (str, bytes, bool)):
                    raise TypeError
                th[PHYSICAL_NAMES.index(key)] = float(val)
            except (TypeError, ValueError):
                raise ValueError(f"{_NAME}: theta.{key}: expected a number, got "
                                 f"{type(val).__name__}") from None
    else:
        th = np.array(_vec(theta, N_PHYS, "theta"), dtype=float)
    _rules.check_physical(th, PHYSICAL_NAMES, _NAME)
    return th


def named_theta(theta: Any = None) -> dict[str, float]:
    """The physical parameters θ by name.

    Parameters
    ----------
    theta : dict or array_like, optional
        As for :func:`theta_vector`.

    Returns
    -------
    dict of str to float
        θ keyed by ``PHYSICAL_NAMES``, in that order.
    """
    return dict(zip(PHYSICAL_NAMES, theta_vector(theta).tolist(), strict=True))


__all__ = ["PHYSICAL_NAMES", "named_params", "named_theta", "theta_vector"]
