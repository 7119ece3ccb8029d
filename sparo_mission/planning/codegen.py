"""C code for CasADi functions, compiled once per configuration and cached on disk.

The cache directory (`default_cache_dir`): $SPARO_PLANNER_CACHE, else $XDG_CACHE_HOME/sparo-mission,
else ~/.cache/sparo-mission - and none without gcc on the PATH. A library is keyed by the hash of
the generated code and the CasADi version (so by vehicle/gripper/settings/N/obstacle count): the
first build of a new configuration compiles it (gcc -O1, ~3-8 s here), later builds load it.
"""
from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import casadi as ca


def default_cache_dir() -> str | None:
    """Where compiled planner libraries live; None when there is no gcc to compile them."""
    if not shutil.which("gcc"):
        return None
    return os.environ.get("SPARO_PLANNER_CACHE") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache"), "sparo-mission")


def compile_functions(functions, cache_dir) -> str:
    """C-generate `functions` into one library, compile it once, return the cached .so path."""
    cache = Path(cache_dir).expanduser()
    cache.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        cg = ca.CodeGenerator("sparo_stage.c", {"with_header": False})
        for f in functions:
            cg.add(f)
        c_path = Path(cg.generate(tmp + os.sep))
        digest = hashlib.sha256(c_path.read_bytes() + ca.__version__.encode()).hexdigest()[:16]
        lib = cache / f"sparo_stage_{digest}.so"
        if not lib.exists():
            tmp_lib = Path(tmp) / lib.name
            subprocess.run(["gcc", "-O1", "-fPIC", "-shared", str(c_path), "-o", str(tmp_lib), "-lm"],
                           check=True, capture_output=True)
            os.replace(tmp_lib, lib) if tmp_lib.stat().st_dev == cache.stat().st_dev else \
                lib.write_bytes(tmp_lib.read_bytes())
    return str(lib)
