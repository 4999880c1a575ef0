"""The C library and the controller FMU refuse the runtime parameters the Python package
refuses (issue 24 B4): one table of bad parameter sets runs through ``Controller.p``, the
C step (ctypes; a refused step returns STEP_BAD_PARAMETER and leaves the caller's τ
untouched) and the FMU's fmi2SetReal (fmi2Error, the rule's text in the log, p kept).
The rules are one table (``LawDesign.rules``, metadata.json ``rules``) that all three
check by, and the bad sets are the shared table of tests/rule_book_table.py (the spec reader
and verify take it in tests/test_rule_book.py): each refusal carries the same rule id."""

from __future__ import annotations

import ctypes
import math
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (
    FMU2Slave,
    defaultCallbacks,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
)
from fmpy.logging import addLoggerProxy
from rule_book_table import BAD, GOOD, limited_text

from codegen.build import BuildOptions
from codegen.pipeline import GenerateConfig, generate
from codegen.spec.reader import MODELS_DIR
from codegen.tools.simulate import import_package

pytestmark = pytest.mark.slow  # compiles the C library and builds FMUs

CC = shutil.which("cc")
STEP_BAD_PARAMETER = 5
TAU_SENTINEL = 7.25

SHIM = """#include <stddef.h>
#include "unicycle_controller.h"
size_t shim_size(void);
size_t shim_p_offset(void);
size_t shim_theta_offset(void);
size_t shim_size(void) { return sizeof(unicycle_controller_t); }
size_t shim_p_offset(void) { return offsetof(unicycle_controller_t, p); }
size_t shim_theta_offset(void) { return offsetof(unicycle_controller_t, theta_hat); }
"""


@pytest.fixture(scope="module")
def limited(tmp_path_factory) -> Path:
    """The unicycle with ``tau_limit`` (the entries tau_limit1, tau_limit2 of p), generated
    with its FMUs."""
    tmp = tmp_path_factory.mktemp("c_refusals")
    spec = tmp / "unicycle.toml"
    spec.write_text(limited_text())
    return generate(str(spec), GenerateConfig(out=tmp / "out",
                                              build=BuildOptions(fmu=True))).path


class _C:
    """The package's standalone C controller as a shared library, through ctypes."""

    def __init__(self, pkg_dir: Path, tmp: Path) -> None:
        assert CC, "a C compiler is needed"
        (tmp / "shim.c").write_text(SHIM)
        lib = tmp / "libctl.so"
        res = subprocess.run([CC, "-O2", "-std=c99", "-Wall", "-Werror", "-shared", "-fPIC",
                              f"-I{pkg_dir}", "-o", str(lib), str(pkg_dir /
                                                                  "unicycle_controller.c"),
                              str(tmp / "shim.c"), "-lm"], capture_output=True, text=True)
        assert res.returncode == 0, res.stderr
        self.lib = ctypes.CDLL(str(lib))
        for f in ("shim_size", "shim_p_offset", "shim_theta_offset"):
            getattr(self.lib, f).restype = ctypes.c_size_t
        self.lib.unicycle_controller_rule.restype = ctypes.c_char_p
        self.lib.unicycle_controller_rule_id.restype = ctypes.c_char_p
        d = ctypes.c_double
        self.lib.unicycle_controller_step.argtypes = [
            ctypes.c_void_p, d, ctypes.POINTER(d), ctypes.POINTER(d), d, ctypes.POINTER(d)]
        self.buf = ctypes.create_string_buffer(self.lib.shim_size())
        self.lib.unicycle_controller_init(self.buf)

    def array(self, offset: int, n: int):
        return (ctypes.c_double * n).from_buffer(self.buf, offset)

    def step(self, q, v, tau) -> int:
        arr = ctypes.c_double * 3
        return self.lib.unicycle_controller_step(
            self.buf, 0.0, arr(*q), (ctypes.c_double * 2)(*v), 1e-3, tau)

    def rule(self) -> str:
        return self.lib.unicycle_controller_rule(
            self.lib.unicycle_controller_check(self.buf)).decode()

    def rule_id(self) -> str:
        return self.lib.unicycle_controller_rule_id(
            self.lib.unicycle_controller_check(self.buf)).decode()


#: where the logger below appends (set by _logged)
_SINK: list[list[str]] = [[]]


def _log(env, instance, status, category, message):
    _SINK[0].append(message.decode())


#: module-level, so it outlives every test: fmpy's native proxy (which formats the "%s"
#: arguments) keeps the last logger it was given in a global, and any FMU error logged
#: after a test-local logger was freed called freed memory (a segfault in a later test)
_LOGGER = fmi2CallbackLoggerTYPE(_log)


def _logged(messages: list[str]) -> fmi2CallbackFunctions:
    """fmpy callbacks whose logger keeps the (formatted) messages."""
    cb = fmi2CallbackFunctions()
    _SINK[0] = messages
    cb.logger = _LOGGER
    cb.allocateMemory = defaultCallbacks.allocateMemory
    cb.freeMemory = defaultCallbacks.freeMemory
    addLoggerProxy(ctypes.byref(cb))
    return cb


def test_bad_parameters_are_refused_by_python_c_and_fmu(limited, tmp_path):
    """The shared table: Controller.p, the C step and the FMU's fmi2SetReal each refuse
    every row, naming the same entry and the row's rule id."""
    pkg = import_package(limited)
    names = list(pkg.P_NAMES)
    rules = __import__(f"{pkg.__name__}._rules", fromlist=["from_json"])
    table = rules.from_json(pkg.metadata["rules"])
    c = _C(limited, tmp_path)
    p = c.array(c.lib.shim_p_offset(), len(names))
    theta_hat = c.array(c.lib.shim_theta_offset(), 2)
    q, v = [0.3, -0.2, 0.5], [0.1, 0.0]
    assert list(p) == list(pkg.P_DEFAULT)
    assert c.lib.unicycle_controller_check(c.buf) == 0 and c.rule() == "ok"
    assert c.rule_id() == ""
    tau = (ctypes.c_double * 2)()
    assert c.step(q, v, tau) == 0  # the defaults pass, tau is written
    first = list(tau)

    md = read_model_description(str(limited / "unicycle_controller.fmu"))
    vr = {x.name: x.valueReference for x in md.modelVariables}
    messages: list[str] = []
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(
        str(limited / "unicycle_controller.fmu"), str(tmp_path / "fmu")),
        modelIdentifier=md.coSimulation.modelIdentifier, instanceName="refusals")
    callbacks = _logged(messages)
    fmu.instantiate(callbacks=callbacks)
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    for row in BAD:
        overrides = row.p
        ctl = pkg.Controller()
        with pytest.raises(ValueError) as e:
            ctl.p = overrides
        said = str(e.value)
        assert said.startswith(f"unicycle: parameter {row.key}: "), (overrides, said)
        assert said.endswith(f" [{row.rule}]"), (overrides, said)
        # the C text: the same row of the rule table (its entry, problem and id)
        rule = next(r for r in table if r.key == row.key and r.id == row.rule)
        c_text = f"parameter {rule.key}: {rule.problem} [{rule.id}]"
        assert np.array_equal(ctl.p, pkg.P_DEFAULT, equal_nan=True)
        # C: refused, nothing written to tau, the states kept
        for nm, val in overrides.items():
            p[names.index(nm)] = val
        tau[0] = tau[1] = TAU_SENTINEL
        before = list(theta_hat)
        assert c.step(q, v, tau) == STEP_BAD_PARAMETER, overrides
        assert list(tau) == [TAU_SENTINEL, TAU_SENTINEL]
        assert list(theta_hat) == before
        assert c.rule() == c_text
        assert c.rule_id() == row.rule
        for nm in overrides:
            p[names.index(nm)] = pkg.P_DEFAULT[names.index(nm)]
        # FMU: fmi2Error, the rule's text in the log, p as it was
        messages.clear()
        keys = [vr[f"p.{nm}"] for nm in overrides]
        with pytest.raises(FMICallException):
            fmu.setReal(keys, list(overrides.values()))
        assert messages == ["fmi2SetReal: refused (the parameters keep their values): "
                            + c_text], overrides
        assert fmu.getReal(keys) == [pkg.P_DEFAULT[names.index(nm)] for nm in overrides]
    # the p that passed again: checked anew (it changed), accepted; from the same states
    # the same tau as the first step
    c.lib.unicycle_controller_init(c.buf)
    assert c.step(q, v, tau) == 0
    assert list(tau) == first
    for overrides, _ in GOOD:
        pkg.Controller().p = overrides
        for nm, val in overrides.items():
            p[names.index(nm)] = val
        assert c.step(q, v, tau) == 0, overrides
        assert all(math.isfinite(x) for x in tau)
        for nm in overrides:
            p[names.index(nm)] = pkg.P_DEFAULT[names.index(nm)]
        fmu.setReal([vr[f"p.{nm}"] for nm in overrides], list(overrides.values()))
    fmu.terminate()
    fmu.freeInstance()


def test_rule_numbers_and_texts_are_the_python_table(limited, tmp_path):
    """NAME_controller_rule(id) for every id is the message of the same row of the table
    the Python package checks by (metadata.json ``rules``); 0 is ok."""
    pkg = import_package(limited)
    rules = __import__(f"{pkg.__name__}._rules", fromlist=["from_json"])
    table = rules.from_json(pkg.metadata["rules"])
    c = _C(limited, tmp_path)
    got = [c.lib.unicycle_controller_rule(k).decode() for k in range(len(table) + 2)]
    assert got == ["ok", *[f"parameter {r.key}: {r.problem} [{r.id}]" for r in table],
                   "unknown rule"]
    ids = [c.lib.unicycle_controller_rule_id(k).decode() for k in range(len(table) + 2)]
    assert ids == ["", *[r.id for r in table], ""]


@pytest.fixture(scope="module")
def gamma_heat(tmp_path_factory) -> Path:
    """The unicycle with a full Gamma matrix (entries Gamma_i_j) and the sin_sum heat
    function (heat_a*, heat_beta*): the posdef, nonzero and distinct rules."""
    tmp = tmp_path_factory.mktemp("c_refusals_gamma")
    text = (MODELS_DIR / "unicycle.toml").read_text()
    text = text.replace("Gamma = [10.0, 10.0]", "Gamma = [[10.0, 1.0], [1.0, 10.0]]")
    text = text.replace('heat = "norm2_sin"',
                        'heat = { kind = "sin_sum", a = [1.0, 0.5], beta = [1.0, 2.0] }')
    spec = tmp / "unicycle.toml"
    spec.write_text(text)
    return generate(str(spec), GenerateConfig(out=tmp / "out")).path


@pytest.mark.parametrize("overrides, c_text", [
    ({"Gamma_1_2": 20.0}, "parameter Gamma: must be symmetric positive definite "
     "[Gamma.posdef]"),
    ({"Gamma_2_2": -1.0}, "parameter Gamma: must be symmetric positive definite "
     "[Gamma.posdef]"),
    ({"heat_a2": 0.0}, "parameter heat: a_j, b_j and beta_j must be non-zero (Remark 3.1) "
     "[heat.nonzero]"),
    ({"heat_beta1": 2.0}, "parameter heat.beta: beta_j must be distinct (Remark 3.1) "
     "[heat.beta.distinct]"),
    ({"Gamma_1_2": -3.0, "heat_beta1": 3.0}, "ok"),  # positive definite, distinct
])
def test_matrix_and_heat_rules_in_c(gamma_heat, tmp_path, overrides, c_text):
    pkg = import_package(gamma_heat)
    names = list(pkg.P_NAMES)
    c = _C(gamma_heat, tmp_path)
    p = c.array(c.lib.shim_p_offset(), len(names))
    for nm, val in overrides.items():
        p[names.index(nm)] = val
    assert c.rule() == c_text
    if c_text == "ok":
        pkg.Controller().p = overrides
    else:
        with pytest.raises(ValueError, match=re.escape(c_text)):
            pkg.Controller().p = overrides


def test_lambda_and_gamma_verdicts_agree_with_numpy(gamma_heat, tmp_path):
    """The C Routh test of Λ and the LDLᵀ test of Γ against numpy's eigenvalues, on 300
    matrices around the boundary (a fixed seed)."""
    pkg = import_package(gamma_heat)
    names = list(pkg.P_NAMES)
    c = _C(gamma_heat, tmp_path)
    p = c.array(c.lib.shim_p_offset(), len(names))
    lam = [names.index(f"Lambda_{i}_{j}") for i in (1, 2) for j in (1, 2)]
    gam = [names.index(nm) for nm in ("Gamma_1_1", "Gamma_1_2", "Gamma_2_2")]
    rng = np.random.default_rng(7)
    verdicts = set()
    for _ in range(300):
        L = rng.uniform(-1.0, 2.0, size=4)
        G = rng.uniform(-1.0, 2.0, size=3)
        for k, x in zip(lam + gam, [*L, *G], strict=True):
            p[k] = x
        want_l = bool(np.all(np.linalg.eigvals(L.reshape(2, 2)).real > 0))
        want_g = bool(np.all(np.linalg.eigvalsh(np.array([[G[0], G[1]], [G[1], G[2]]])) > 0))
        got = c.rule()
        want = ("parameter Lambda: needs all eigenvalues in the right half plane "
                "[Lambda.hurwitz]" if not want_l else
                "parameter Gamma: must be symmetric positive definite [Gamma.posdef]"
                if not want_g else "ok")
        assert got == want, (L, G)
        verdicts.add(want)
    assert len(verdicts) == 3  # every outcome was met
