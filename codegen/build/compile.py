"""Compile the CasADi C of a package into one shared library (the build options)."""

from __future__ import annotations

import os
import shutil
import subprocess
from dataclasses import dataclass
from pathlib import Path


@dataclass(frozen=True)
class BuildOptions:
    """How the package's C is compiled: ``compile=False`` ships only serialized functions;
    ``fmu=True`` adds the controller as an FMI 2.0 co-simulation FMU
    (``NAME_controller.fmu``, :mod:`codegen.build.fmu`), which needs the compiler."""

    compile: bool = True
    cc: str = "cc"
    cflags: tuple[str, ...] = ("-O3", "-fPIC")
    ldflags: tuple[str, ...] = ("-shared",)
    fmu: bool = False


def compile_library(cfg: BuildOptions, sources: list[Path], lib: Path) -> str | None:
    """Compile the CasADi C into one shared library, the sources in parallel (one
    compiler per core); return an error text on failure. Only the library is kept."""
    cc = shutil.which(cfg.cc)
    if cc is None:
        return f"no C compiler {cfg.cc!r} on PATH"
    cwd = lib.parent
    objs = [src.with_suffix(".o") for src in sources]
    jobs = max(1, min(len(sources), os.cpu_count() or 1))
    pending = [[cc, *cfg.cflags, "-c", "-o", o.name, o.with_suffix(".c").name] for o in objs]
    running: list[tuple[list[str], subprocess.Popen]] = []
    err = None
    try:
        while pending or running:
            while pending and len(running) < jobs:
                cmd = pending.pop(0)
                running.append((cmd, subprocess.Popen(cmd, cwd=cwd, stdout=subprocess.PIPE,
                                                      stderr=subprocess.PIPE, text=True)))
            cmd, proc = running.pop(0)
            _, stderr = proc.communicate()
            if proc.returncode != 0 and err is None:
                err = f"{' '.join(cmd)} failed: {stderr.strip()[:400]}"
        if err is None:
            cmd = [cc, *cfg.ldflags, "-o", lib.name, *[o.name for o in objs], "-lm"]
            res = subprocess.run(cmd, capture_output=True, text=True, cwd=cwd)
            if res.returncode != 0:
                err = f"{' '.join(cmd)} failed: {res.stderr.strip()[:400]}"
    finally:
        for _, proc in running:
            proc.kill()
            proc.wait()
        for o in objs:
            o.unlink(missing_ok=True)
    return err

