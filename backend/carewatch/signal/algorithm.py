"""The small base of CareWatch's algorithms (the gaitmap convention).

An algorithm is configured in ``__init__`` with keyword-only parameters,
each stored under its own name; one action method (``run``, ``detect``,
``fit``…) sets results in attributes ending in ``_`` and returns ``self``
or a result.  ``clone()`` gives a fresh, unrun copy with the same (or some
changed) parameters, so a configured instance is never mutated to try
another setting.  ``tests/test_algorithms.py`` checks every subclass: the
parameters are keyword-only, stored, documented under *Parameters* in the
class docstring, and the result attributes under *Attributes*.
"""

from __future__ import annotations

import copy
import inspect
from typing import Any, Self


class Algorithm:
    """Base class: parameters from ``__init__``'s signature, ``get_params()`` and ``clone()``."""

    @classmethod
    def parameter_names(cls) -> list[str]:
        return [name for name in inspect.signature(cls.__init__).parameters if name != "self"]

    def get_params(self) -> dict[str, Any]:
        """The parameters this instance was configured with (nested algorithms as instances)."""
        return {name: getattr(self, name) for name in self.parameter_names()}

    def clone(self, **changes: Any) -> Self:
        """A new, unrun instance with the same parameters (nested algorithms cloned too), ``changes`` applied."""
        params = {
            name: value.clone() if isinstance(value, Algorithm) else copy.deepcopy(value)
            for name, value in self.get_params().items()
        }
        return type(self)(**(params | changes))
