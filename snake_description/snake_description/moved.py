"""Old import names of modules that moved to another package (they keep working).

``alias(old, new)`` makes ``old`` the very module ``new`` in ``sys.modules``:
one module object under two names, so classes, module state and monkeypatches
are shared (a re-exporting copy would make ``isinstance`` and patching differ
by import path). Used by the modules that moved into snake_energy.
"""
from __future__ import annotations

import importlib
import sys
from types import ModuleType


def alias(old: str, new: str, submodules: tuple[str, ...] = ()) -> ModuleType:
    """Register module ``new`` (and its ``submodules``) under the name ``old``."""
    module = importlib.import_module(new)
    sys.modules[old] = module
    for name in submodules:
        sys.modules[f'{old}.{name}'] = importlib.import_module(f'{new}.{name}')
    return module
