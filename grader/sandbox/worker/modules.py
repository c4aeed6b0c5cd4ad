"""Run a problem's file as a module of its own, its sibling imports (`from utils import ...`)
given this problem's modules: the trusted side (loading.py) and a worker (runtime.py) alike."""
from __future__ import annotations

import importlib.util
import sys
from pathlib import Path


def exec_file(modname: str, path, siblings: dict, file_as=None):
    """The module `modname` made from the file at `path`, with `siblings` in sys.modules while
    it runs (restored afterwards). Raises whatever the file's code raises; the bytes are
    compiled as the interpreter would (PEP 263: a BOM or an encoding cookie is honoured)."""
    module = importlib.util.module_from_spec(importlib.util.spec_from_file_location(modname, path))
    if file_as is not None:
        module.__file__ = str(file_as)  # paths relative to the file land where the student's file is
    saved = {s: sys.modules.get(s) for s in siblings}
    sys.modules.update(siblings)
    sys.modules[modname] = module
    try:
        exec(compile(Path(path).read_bytes(), str(path), "exec"), module.__dict__)
    except BaseException:
        sys.modules.pop(modname, None)
        raise
    finally:
        for s, old in saved.items():
            if old is None:
                sys.modules.pop(s, None)
            else:
                sys.modules[s] = old
    return module
