"""Every registered method as a plain record (``graspbench list methods`` and ``graspbench.list_methods``)."""

from __future__ import annotations

from typing import Any

from graspbench.methods import all_methods
from graspbench.problems.model import FEATURES


def method_rows() -> list[dict[str, Any]]:
    return [
        {
            "name": name,
            "cone": str(cls.cone),
            "objective": str(cls.objective),
            "family": cls.family,
            "available": cls.available(),
            "warm_start": cls.supports_warm_start,
            # the contact models beyond point contacts it can express (problems.model.FEATURES)
            "supports": [f for f in FEATURES if f in getattr(cls, "supports", ())],
            "options": dict(cls.options),
            "description": cls.description,
        }
        for name, cls in all_methods().items()
    ]
