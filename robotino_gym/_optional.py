"""Lazy imports of optional dependencies, with an error that names the extra to install."""

from __future__ import annotations

import importlib
from types import ModuleType

_EXTRA_OF = {
    "matplotlib": "render",
    "moviepy": "render",
    "stable_baselines3": "train",
    "torch": "train",
    "tensorboard": "train",
    "tqdm": "train",
    "rich": "train",
    "yaml": "train",
    "optuna": "tune",
    "psycopg": "sweep",
    "sqlalchemy": "sweep",
}


def require(module: str) -> ModuleType:
    """Import `module` or raise an ImportError naming the extra that provides it."""
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        top = module.split(".")[0]
        extra = _EXTRA_OF.get(top, "all")
        raise ImportError(
            f"{module!r} is needed for this feature; install it with "
            f"`pip install 'robotino_gym[{extra}]'`"
        ) from exc
