"""The standalone C controller (NAME_controller.c + main.c): plain C99 and libm only, the
same τ as the Python Controller, and model-prefixed symbols so several link together."""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from codegen.pipeline import GenerateConfig, generate
from codegen.spec.reader import MODELS_DIR
from codegen.tools.simulate import import_package

CC = shutil.which("cc")
CFLAGS = ["-O2", "-std=c99", "-Wall", "-Werror"]

pytestmark = [pytest.mark.skipif(CC is None, reason="no C compiler 'cc' on PATH"),
              pytest.mark.slow]  # compiles C programs


@pytest.fixture(scope="session")
def unicycle_dir(shared_package) -> Path:
    return shared_package("unicycle")


@pytest.fixture(scope="session")
def unicycle2_dir(tmp_path_factory) -> Path:
    """The unicycle once more under another model name: identical code but for the prefix,
    so every internal CasADi helper name would clash without the per-model prefixes."""
    src = tmp_path_factory.mktemp("unicycle2_spec") / "unicycle2.toml"
    text, n = re.subn(r'(?m)^name = "unicycle"$', 'name = "unicycle2"',
                      (MODELS_DIR / "unicycle.toml").read_text())
    assert n == 1
    src.write_text(text)
    out = tmp_path_factory.mktemp("unicycle2_out")
    return generate(str(src), GenerateConfig(out=out)).path


def _build(tmp_path: Path, exe: str, sources: list[Path], includes: list[Path]) -> Path:
    target = tmp_path / exe
    cmd = [CC, *CFLAGS, *[f"-I{p}" for p in includes], "-o", str(target),
           *[str(s) for s in sources], "-lm"]
    res = subprocess.run(cmd, capture_output=True, text=True, cwd=tmp_path)
    assert res.returncode == 0, f"{' '.join(cmd)}\n{res.stderr}"
    assert res.stderr.strip() == "", res.stderr
    return target


def _run(exe: Path, *args) -> list[list[float]]:
    res = subprocess.run([str(exe), *[repr(float(a)) if not isinstance(a, int) else str(a)
                                      for a in args]],
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr
    rows = []
    for k, line in enumerate(res.stdout.splitlines()):
        parts = line.split()
        assert int(parts[0]) == k
        rows.append([float(x) for x in parts[1:]])
    return rows


def _rel(a, b) -> float:
    a = np.asarray(a, dtype=float).reshape(-1)
    b = np.asarray(b, dtype=float).reshape(-1)
    return float(np.max(np.abs(a - b))) / max(float(np.max(np.abs(b))), 1e-300)


def test_header_is_plain_c(unicycle_dir):
    for f in ("unicycle_controller.c", "unicycle_controller.h", "main.c"):
        src = (unicycle_dir / f).read_text()
        includes = set(re.findall(r'#include\s+[<"]([^>"]+)[>"]', src))
        # no tgmath.h, not even for -DUNICYCLE_REAL=float (newlib's breaks: issue 30)
        assert includes <= {"unicycle_controller.h", "math.h", "stdio.h",
                            "stdlib.h", "string.h"}, (f, includes)
        assert "casadi/" not in src and "casadi.h" not in src


@pytest.mark.parametrize("q, v, dt, steps", [
    ([0.3, -0.2, 0.5], [0.1, 0.2], 1e-3, 50),
    ([-1.1, 0.7, 2.9], [-0.4, 0.25], 1e-2, 30),
    ([0.0, 0.0, 0.0], [0.0, 0.0], 1e-3, 5),
])
def test_c_example_matches_python_controller(unicycle_dir, tmp_path, q, v, dt, steps):
    exe = _build(tmp_path, "unicycle_example",
                 [unicycle_dir / "main.c", unicycle_dir / "unicycle_controller.c"],
                 [unicycle_dir])
    rows = _run(exe, steps, dt, *q, *v)
    assert len(rows) == steps
    pkg = import_package(unicycle_dir)
    c = pkg.Controller()
    for k, tau_c in enumerate(rows):
        tau_py = c.step(k * dt, np.array(q), np.array(v), dt)
        assert len(tau_c) == pkg.N_TAU
        assert _rel(tau_c, tau_py) <= 1e-12, (k, tau_c, tau_py)


TWO_MODELS = r"""
#include <math.h>
#include <stdio.h>
#include "unicycle_controller.h"
#include "unicycle2_controller.h"

int main(void) {
  unicycle_controller_t a;
  unicycle2_controller_t b;
  double q[UNICYCLE_NQ] = {0.3, -0.2, 0.5}, v[UNICYCLE_NV] = {0.1, 0.2};
  double qbad[UNICYCLE2_NQ] = {0.3, NAN, 0.5};
  double ta[UNICYCLE_NTAU], tb[UNICYCLE2_NTAU], th0;
  int k, rc;
  unicycle_controller_init(&a);
  unicycle2_controller_init(&b);
  for (k = 0; k < 20; ++k) {
    if (unicycle_controller_step(&a, k * 1e-3, q, v, 1e-3, ta)) return 1;
    if (unicycle2_controller_step(&b, k * 1e-3, q, v, 1e-3, tb)) return 1;
    printf("%d %.17g %.17g %.17g %.17g\n", k, ta[0], ta[1], tb[0], tb[1]);
  }
  th0 = b.theta_hat[0];
  rc = unicycle2_controller_step(&b, 1.0, qbad, v, 1e-3, tb);
  fprintf(stderr, "nan rc=%d kept=%d\n", rc, b.theta_hat[0] == th0);
  return 0;
}
"""


def test_two_models_link_into_one_program(unicycle_dir, unicycle2_dir, tmp_path):
    main = tmp_path / "two.c"
    main.write_text(TWO_MODELS)
    exe = _build(tmp_path, "two", [main, unicycle_dir / "unicycle_controller.c",
                                   unicycle2_dir / "unicycle2_controller.c"],
                 [unicycle_dir, unicycle2_dir])
    res = subprocess.run([str(exe)], capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr
    pkg = import_package(unicycle_dir)
    c = pkg.Controller()
    lines = res.stdout.splitlines()
    assert len(lines) == 20
    for k, line in enumerate(lines):
        vals = [float(x) for x in line.split()[1:]]
        tau_py = c.step(k * 1e-3, [0.3, -0.2, 0.5], [0.1, 0.2], 1e-3)
        assert vals[:2] == vals[2:], "the same spec under two names gave different tau"
        assert _rel(vals[:2], tau_py) <= 1e-12, (k, vals, tau_py)
    # a NaN measurement is refused (return code 2) and the states stay as they were
    assert "nan rc=2 kept=1" in res.stderr, res.stderr
    # and the externally visible symbols all carry the model prefix
    nm = shutil.which("nm")
    if nm:
        for name, d in (("unicycle", unicycle_dir), ("unicycle2", unicycle2_dir)):
            obj = tmp_path / f"{name}.o"
            subprocess.run([CC, *CFLAGS, "-c", "-o", str(obj),
                            str(d / f"{name}_controller.c")], check=True, cwd=tmp_path)
            out = subprocess.run([nm, "-g", "--defined-only", str(obj)], capture_output=True,
                                 text=True, check=True).stdout
            syms = [ln.split()[-1] for ln in out.splitlines() if ln.strip()]
            assert syms
            bad = [s for s in syms if not s.startswith(f"{name}_")]
            assert not bad, f"{name}: unprefixed global symbols {bad}"


ONE_MODEL_BOTH = r"""
#include <stdio.h>
#include "unicycle_controller.h"

int main(void) {
  unicycle_controller_t c;
  double q[3] = {0.3, -0.2, 0.5}, v[2] = {0.1, 0.2}, tau[2];
  unicycle_controller_init(&c);
  if (unicycle_controller_step(&c, 0.0, q, v, 1e-3, tau)) return 1;
  printf("%.17g %.17g\n", tau[0], tau[1]);
  return 0;
}
"""


def test_controller_links_next_to_the_casadi_functions(unicycle_dir, tmp_path):
    """The template promises "static, model-prefixed" CasADi code in NAME_controller.c, so a
    program may use the standalone controller together with NAME_functions.c (the CasADi C
    of every function, e.g. for the plant): the two must not define the same symbols."""
    main = tmp_path / "both.c"
    main.write_text(ONE_MODEL_BOTH)
    exe = _build(tmp_path, "both", [main, unicycle_dir / "unicycle_controller.c",
                                    unicycle_dir / "unicycle_functions.c"], [unicycle_dir])
    rows = subprocess.run([str(exe)], capture_output=True, text=True, check=True).stdout
    tau = [float(x) for x in rows.split()]
    exp = import_package(unicycle_dir).Controller().step(0.0, [0.3, -0.2, 0.5], [0.1, 0.2],
                                                         1e-3)
    assert _rel(tau, exp) <= 1e-12
