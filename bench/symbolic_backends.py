"""symengine and python-flint against pure sympy for the stages that dominate the N-trailer
derivation (issue 14, "Dependencies made for this").

    python bench/symbolic_backends.py            # K = 2, 3, 4
    python bench/symbolic_backends.py --quick    # K = 2, 3, shorter limits

Needs ``symengine`` and ``python-flint`` next to the package (a separate venv: they are not
dependencies of nhcodegen). Writes ``bench/results/symbolic_backends.json`` and prints a
table. A benchmark, not a test: nothing in the pipeline is changed or imported beyond the
public symbolic helpers.

The model is the unicycle towing K trailers, built here from the formulas of
``codegen/models/unicycle_two_trailers.toml`` (checked against that file for K = 2):
h1 = x - sum d_i cos th_i, h2 = y - sum d_i sin th_i, th_i' = sin(th_{i-1} - th_i)/d_i
prod_{j<i} cos(th_{j-1} - th_j) v1, masses m_i and inertias I_i per body.

Operations (each backend starts from the same inputs; the sympy inputs are the pipeline's):

1. ``lie``: the chain T1 = (h1, h2, L_f1 h2, ..., L_f1^(n-2) h2) of ``construct_from_h``.
2. ``det``: det(dT1/dq), the n x n Jacobian (``chained_form``'s detJ).
3. ``M2`` = T2^T M1 T2 and ``T2dot`` = sum dT2/dq_i qdot_i of the transform (12), with T2 =
   adj(A)/det(A) from ``codegen.symbolic.inverse``.
4. ``normal``: the normal form of the biggest unsimplified entry of M2 and of T2dot:
   ``trig_normal`` (pure sympy) against flint (map to t = tan(th/2), cancel by gcd).

Backends: ``sympy+simp`` (what the pipeline does: the operation, then ``simp``/``simp_matrix``),
``sympy raw`` (the operation without simplification), ``symengine`` (raw, and with
``expand``; symengine has no trigonometric normal form), ``sympy field`` (the project's
``TanHalfField`` or sympy's sparse polynomial rings: the flint algorithm in pure Python), and
``flint`` (the field QQ(t_i, x, y, params) as reduced fractions of ``fmpz_mpoly``, gcd
cancellation after every operation, so every result is canonical).

Agreement: every result is evaluated exactly at 3 random points of the tan-half-angle
parametrisation (t_i = tan(th_i/2), cos = (1-t^2)/(1+t^2), sin = 2t/(1+t^2), every other
symbol random) in the prime field F_p, p = 2^61 - 1, and compared with the sympy result;
two different rational functions of total degree <= D agree at a random point with
probability <= D/p < 1e-15 (Schwartz-Zippel). The normal forms of operation 4 are compared
exactly as well (the trig_normal output mapped to the field equals flint's fraction).

Each measurement runs in a forked child with a time limit (best of up to 3 runs; one run
when a run takes more than a third of the limit); "> N s" when it did not finish.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import pickle
import platform
import random
import subprocess
import sys
import tempfile
import time
import tomllib
from pathlib import Path

import flint
import symengine as se
import sympy as sp

import codegen
from codegen.model.reduction import time_derivative
from codegen.symbolic import inverse, lie_derivative, node_count, simp, simp_matrix, trig_normal
from codegen.symbolic.tan_half import TanHalfField

ROOT = Path(__file__).resolve().parent.parent
OUT = ROOT / "bench" / "results" / "symbolic_backends.json"
P = 2**61 - 1
N_POINTS = 3
sys.setrecursionlimit(100000)


# --- the model ------------------------------------------------------------------------

class Model:
    """Unicycle towing K trailers: q, S, h1, h2, the mass matrix M, f1, M1 = S^T M S."""

    def __init__(self, K: int):
        self.K = K
        x, y = sp.symbols("x y", real=True)
        th = sp.symbols(f"theta0:{K + 1}", real=True)
        self.angles = th
        self.q = q = (x, y, *th)
        self.n = n = len(q)
        self.d = d = sp.symbols(f"d1:{K + 1}", positive=True)
        self.m = m = sp.symbols(f"m0:{K + 1}", positive=True)
        self.I = inertia = sp.symbols(f"I0:{K + 1}", positive=True)
        self.v = v = sp.symbols("v1 v2", real=True)
        col = [sp.cos(th[0]), sp.sin(th[0]), sp.Integer(0)]
        for i in range(1, K + 1):
            e = sp.sin(th[i - 1] - th[i]) / d[i - 1]
            for j in range(1, i):
                e = e * sp.cos(th[j - 1] - th[j])
            col.append(e)
        self.S = S = sp.zeros(n, 2)
        for i, c in enumerate(col):
            S[i, 0] = c
        S[2, 1] = 1
        self.h1 = x - sum(d[i] * sp.cos(th[i + 1]) for i in range(K))
        self.h2 = y - sum(d[i] * sp.sin(th[i + 1]) for i in range(K))
        qd = sp.symbols(f"qd0:{n}", real=True)
        P_ = sp.Matrix([qd[0], qd[1]])
        ke = m[0] / 2 * (P_.T * P_)[0] + inertia[0] / 2 * qd[2] ** 2
        for i in range(1, K + 1):
            P_ = P_ + d[i - 1] * sp.Matrix([sp.sin(th[i]), -sp.cos(th[i])]) * qd[2 + i]
            ke += m[i] / 2 * (P_.T * P_)[0] + inertia[i] / 2 * qd[2 + i] ** 2
        self.M = sp.hessian(sp.expand(ke), qd)
        self.qdot = S * sp.Matrix(v)
        self.params = (*d, *m, *inertia)
        self.others = (x, y, *self.params, *v)   # every non-angle symbol
        # as in construct_from_h / generator_of: f1 = s1 / simp(L_s1 h1)
        self.scale = simp(lie_derivative(self.h1, S[:, 0], q))
        self.f1 = S[:, 0] / self.scale
        t0 = time.perf_counter()
        self.M1 = simp_matrix(S.T * self.M * S)   # reduce_dynamics (7)
        self.t_M1 = time.perf_counter() - t0

    def check_bundled(self) -> None:
        """For K = 2: S and h1, h2 are those of the bundled model's spec file."""
        spec = tomllib.loads((ROOT / "codegen" / "models" / "unicycle_two_trailers.toml")
                             .read_text())
        loc = {s.name: s for s in (*self.q, *self.params)}
        S = sp.Matrix([[sp.sympify(c, locals=loc) for c in row]
                       for row in spec["constraints"]["S"]])
        assert sp.expand(S - self.S) == sp.zeros(*S.shape), "S differs from the spec file"
        for key, h in (("h1", self.h1), ("h2", self.h2)):
            assert sp.expand(sp.sympify(spec["chained"][key], locals=loc) - h) == 0, key


# --- exact evaluation at points mod p ---------------------------------------------------

def _points(model: Model, seed: int = 14) -> list[dict]:
    """Random points: {angle name: t = tan(th/2), other symbol name: value}, all in F_p."""
    rng = random.Random(seed)
    return [{s.name: rng.randrange(2, P - 1) for s in (*model.angles, *model.others)}
            for _ in range(N_POINTS)]


def _inv(a: int) -> int:
    if a % P == 0:
        raise ZeroDivisionError("pole at the sample point")
    return pow(a, P - 2, P)


class Evaluator:
    """Value mod p of a sympy or symengine expression at one point (memoised on the DAG)."""

    def __init__(self, point: dict, angles: set[str]):
        self.pt = point
        self.angles = angles
        self.memo: dict = {}
        self.unit: dict = {}     # angle -> (cos, sin) mod p
        for a in angles:
            t = point[a]
            w = _inv(1 + t * t)
            self.unit[a] = ((1 - t * t) * w % P, 2 * t * w % P)

    def linear(self, e) -> dict:
        """Integer linear form of a trig argument: {angle name: k}."""
        if _is_symbol(e):
            return {str(e): 1}
        if _kind(e) == "Mul":
            c, rest = 1, None
            for a in e.args:
                if _is_number(a):
                    c *= int(a)
                else:
                    rest = a
            return {k: c * v for k, v in self.linear(rest).items()}
        if _kind(e) == "Add":
            out: dict = {}
            for a in e.args:
                for k, v in self.linear(a).items():
                    out[k] = out.get(k, 0) + v
            return out
        raise ValueError(f"not a linear trig argument: {e}")

    def trig(self, arg) -> tuple[int, int]:
        re, im = 1, 0
        for a, k in self.linear(arg).items():
            c, s = self.unit[a]
            if k < 0:
                s, k = -s, -k
            for _ in range(k):
                re, im = (re * c - im * s) % P, (re * s + im * c) % P
        return re, im

    def __call__(self, e) -> int:
        key = e
        if key in self.memo:
            return self.memo[key]
        kind = _kind(e)
        if kind == "Add":
            out = sum(self(a) for a in e.args) % P
        elif kind == "Mul":
            out = 1
            for a in e.args:
                out = out * self(a) % P
        elif kind == "Pow":
            b, k = self(e.args[0]), int(e.args[1])
            out = pow(b, k, P) if k >= 0 else pow(_inv(b), -k, P)
        elif kind == "sin":
            out = self.trig(e.args[0])[1]
        elif kind == "cos":
            out = self.trig(e.args[0])[0]
        elif kind == "Symbol":
            out = self.pt[str(e)] % P
        elif kind == "Number":
            r = sp.Rational(str(e)) if not isinstance(e, sp.Basic) else sp.Rational(e)
            out = int(r.p) * _inv(int(r.q)) % P
        else:
            raise ValueError(f"cannot evaluate {type(e)}: {e}")
        self.memo[key] = out
        return out


_SE_KIND = {"Add": "Add", "Mul": "Mul", "Pow": "Pow", "Sin": "sin", "Cos": "cos",
            "Symbol": "Symbol"}


def _kind(e) -> str:
    if isinstance(e, sp.Basic):
        if e.is_Add:
            return "Add"
        if e.is_Mul:
            return "Mul"
        if e.is_Pow:
            return "Pow"
        if isinstance(e, sp.sin):
            return "sin"
        if isinstance(e, sp.cos):
            return "cos"
        if e.is_Symbol:
            return "Symbol"
        if e.is_Rational:
            return "Number"
        return type(e).__name__
    if isinstance(e, se.Number):
        return "Number"
    return _SE_KIND.get(type(e).__name__, type(e).__name__)


def _is_symbol(e) -> bool:
    return _kind(e) == "Symbol"


def _is_number(e) -> bool:
    return _kind(e) == "Number"


# --- the field QQ(t_i, other symbols) over python-flint ----------------------------------

class Field:
    """Reduced fractions (num, den) of fmpz_mpoly, den with positive leading coefficient:
    a canonical form (gcd-cancelled after every operation). t_i = tan(theta_i/2)."""

    def __init__(self, model: Model):
        self.angles = [a.name for a in model.angles]
        self.names = [f"t_{a}" for a in self.angles] + [s.name for s in model.others]
        self.ctx = flint.fmpz_mpoly_ctx.get(tuple(self.names), "degrevlex")
        gens = self.ctx.gens()
        self.t = dict(zip(self.angles, gens[:len(self.angles)], strict=True))
        self.g = dict(zip([s.name for s in model.others], gens[len(self.angles):],
                          strict=True))
        self.one = self.ctx.constant(1)
        self.zero = self.ctx.constant(0)
        self.idx = {n: i for i, n in enumerate(self.names)}

    # arithmetic (Henrici's gcd tricks for reduced operands)
    def norm(self, num, den):
        if num.is_zero():
            return (self.zero, self.one)
        g = num.gcd(den)
        if not g.is_one():
            num, den = num / g, den / g
        if den.leading_coefficient() < 0:
            num, den = -num, -den
        return (num, den)

    def const(self, p: int, q: int = 1):
        return self.norm(self.ctx.constant(p), self.ctx.constant(q))

    def add(self, a, b):
        (an, ad), (bn, bd) = a, b
        if an.is_zero():
            return b
        if bn.is_zero():
            return a
        g = ad.gcd(bd)
        if g.is_one():
            return self.norm(an * bd + bn * ad, ad * bd)
        adg, bdg = ad / g, bd / g
        num = an * bdg + bn * adg
        if num.is_zero():
            return (self.zero, self.one)
        g2 = num.gcd(g)
        if not g2.is_one():
            num, g = num / g2, g / g2
        den = adg * bdg * g   # (a/b + c/d) reduced: num / (b/g) (d/g) (g/g2)
        if den.leading_coefficient() < 0:
            num, den = -num, -den
        return (num, den)

    def neg(self, a):
        return (-a[0], a[1])

    def sub(self, a, b):
        return self.add(a, self.neg(b))

    def mul(self, a, b):
        (an, ad), (bn, bd) = a, b
        if an.is_zero() or bn.is_zero():
            return (self.zero, self.one)
        g1, g2 = an.gcd(bd), bn.gcd(ad)
        if not g1.is_one():
            an, bd = an / g1, bd / g1
        if not g2.is_one():
            bn, ad = bn / g2, ad / g2
        num, den = an * bn, ad * bd
        if den.leading_coefficient() < 0:
            num, den = -num, -den
        return (num, den)

    def inv(self, a):
        if a[0].is_zero():
            raise ZeroDivisionError
        num, den = a[1], a[0]
        if den.leading_coefficient() < 0:
            num, den = -num, -den
        return (num, den)

    def pow(self, a, k: int):
        if k < 0:
            a, k = self.inv(a), -k
        return (a[0] ** k, a[1] ** k)

    def _pd(self, p, sym: str):
        """d p / d sym of a polynomial, sym a coordinate name (angles: (1+t^2)/2 d/dt)."""
        if sym in self.t:
            t = self.t[sym]
            return p.derivative(self.idx[f"t_{sym}"]) * (1 + t * t), 2
        return p.derivative(self.idx[sym]), 1

    def diff(self, a, sym: str):
        num, den = a
        dn, cn = self._pd(num, sym)
        dd, cd = self._pd(den, sym)
        c = max(cn, cd)
        top = dn * (c // cn) * den - num * dd * (c // cd)
        return self.norm(top, den * den * c)

    def lie(self, h, f: list, q: list[str]):
        out = (self.zero, self.one)
        for qi, fi in zip(q, f, strict=True):
            if not fi[0].is_zero():
                out = self.add(out, self.mul(self.diff(h, qi), fi))
        return out

    # conversion from sympy
    def from_sympy(self, e, memo: dict | None = None):
        memo = {} if memo is None else memo
        if e in memo:
            return memo[e]
        if e.is_Rational:
            out = self.const(int(e.p), int(e.q))
        elif e.is_Symbol:
            if e.name in self.t:
                raise ValueError(f"angle {e} outside sin/cos")
            out = (self.g[e.name], self.one)
        elif e.is_Add:
            out = (self.zero, self.one)
            for a in e.args:
                out = self.add(out, self.from_sympy(a, memo))
        elif e.is_Mul:
            out = self.const(1)
            for a in e.args:
                out = self.mul(out, self.from_sympy(a, memo))
        elif e.is_Pow:
            out = self.pow(self.from_sympy(e.args[0], memo), int(e.args[1]))
        elif isinstance(e, sp.sin | sp.cos):
            re, im, den = self._unit(e.args[0])
            out = self.norm(im if isinstance(e, sp.sin) else re, den)
        else:
            raise ValueError(f"unsupported: {e}")
        memo[e] = out
        return out

    def _unit(self, arg):
        """cos + i sin of an integer combination of the angles: prod (1 + i t)^(2k) /
        (1 + t^2)^|k| (conjugate for k < 0) as (re, im, den)."""
        re, im, den = self.one, self.zero, self.one
        for a, k in arg.as_coefficients_dict().items():
            t = self.t[a.name]
            s = 1 if k > 0 else -1
            for _ in range(2 * abs(int(k))):
                re, im = re - im * (s * t), re * (s * t) + im
            den = den * (1 + t * t) ** abs(int(k))
        return re, im, den

    def values(self, a, points: list[dict]) -> list[int]:
        out = []
        for pt in points:
            args = [pt[n[2:]] if n.startswith("t_") else pt[n] for n in self.names]
            num, den = int(a[0](*args)) % P, int(a[1](*args)) % P
            out.append(num * _inv(den) % P)
        return out

    @staticmethod
    def size(a) -> int:
        return len(a[0]) + len(a[1])


# --- the harness ------------------------------------------------------------------------

class Ctx:
    """What one K's measurements share: the model, points, field, and the results."""

    def __init__(self, K: int, limit: float):
        self.K = K
        self.limit = limit
        self.rows: list[dict] = []
        t0 = time.perf_counter()
        self.model = Model(K)
        self.t_model = time.perf_counter() - t0
        if K == 2:
            self.model.check_bundled()
        self.points = _points(self.model)
        self.F = Field(self.model)
        self.angle_names = {a.name for a in self.model.angles}
        self.ref: dict = {}   # operation -> values of the sympy reference

    def sym_values(self, exprs: list) -> list[list[int]]:
        out = []
        for pt in self.points:
            ev = Evaluator(pt, self.angle_names)
            out.append([ev(e) for e in exprs])
        return out

    def flint_values(self, elems: list) -> list[list[int]]:
        cols = [self.F.values(a, self.points) for a in elems]
        return [[c[i] for c in cols] for i in range(N_POINTS)]


def _child(conn, fn, post, limit):
    """Run fn up to 3 times within limit, send the times, then post(result)."""
    times: list[float] = []
    res = None
    start = time.perf_counter()
    for _ in range(3):
        t0 = time.perf_counter()
        res = fn()
        times.append(time.perf_counter() - t0)
        if times[-1] > limit / 3 or time.perf_counter() - start + times[-1] > limit:
            break
    conn.send(("times", times))
    try:
        conn.send(("post", post(res)))
    except Exception as exc:  # report, do not hide
        conn.send(("error", f"{type(exc).__name__}: {exc}"))
    conn.close()


def measure(ctx: Ctx, op: str, backend: str, fn, post, *, ref: bool = False,
            keep: str | None = None, note: str = "") -> dict:
    """Time ``fn`` in a forked child; ``post(result)`` gives (size, values[, kept]).

    The first backend of an operation with ``ref`` provides the reference values; the
    others are compared with them. ``keep`` stores the child's pickled third item in ctx.
    """
    limit = ctx.limit
    parent, child = mp.Pipe(duplex=False)
    proc = mp.get_context("fork").Process(target=_child, args=(child, fn, post, limit))
    proc.start()
    child.close()
    row = {"K": ctx.K, "op": op, "backend": backend, "note": note}
    if not parent.poll(limit * 1.2 + 5):
        proc.kill()
        proc.join()
        row.update(best=None, times=[], status=f"> {limit:.0f} s", agree=None, size=None)
        ctx.rows.append(row)
        _print_row(row)
        return row
    try:
        _, times = parent.recv()
    except EOFError:   # the child died (out of memory, an abort in a C library)
        proc.join()
        row.update(best=None, times=[], status=f"died (exit {proc.exitcode})", agree=None,
                   size=None)
        ctx.rows.append(row)
        _print_row(row)
        return row
    row.update(best=min(times), times=times, status="ok")
    if parent.poll(900):
        try:
            tag, payload = parent.recv()
        except EOFError:
            tag, payload = "error", f"child died (exit {proc.join() or proc.exitcode})"
        if tag == "post":
            size, values = payload[0], payload[1]
            row["size"] = size
            if keep is not None:
                setattr(ctx, keep, pickle.loads(payload[2]))
            if ref:
                ctx.ref[op] = values
                row["agree"] = "reference"
            elif op in ctx.ref:
                row["agree"] = values == ctx.ref[op]
            else:
                ctx.ref[op] = values
                row["agree"] = "reference (first to finish)"
        else:
            row.update(size=None, agree=None, status=f"post failed: {payload}")
    else:
        row.update(size=None, agree=None, status="agreement check timed out")
    proc.kill()
    proc.join()
    ctx.rows.append(row)
    _print_row(row)
    return row


def _print_row(row: dict) -> None:
    best = f"{row['best']:.3f} s" if row.get("best") is not None else row["status"]
    print(f"  K={row['K']} {row['op']:<8} {row['backend']:<26} {best:>12}  size={row.get('size')}"
          f"  agree={row.get('agree')}  {row.get('note', '')}", flush=True)


def _sym_post(ctx: Ctx, keep: bool = False):
    def post(res):
        exprs = list(res)
        size = sum(node_count(e) for e in exprs)
        out = (size, ctx.sym_values(exprs))
        return out + ((pickle.dumps(res),) if keep else ())
    return post


def _se_post(ctx: Ctx):
    def post(res):
        exprs = list(res)
        size = sum(_se_nodes(e, {}) for e in exprs)
        return size, ctx.sym_values(exprs)
    return post


def _se_nodes(e, memo: dict) -> int:
    """Tree size of a symengine expression (what sympy's node_count counts)."""
    if e not in memo:
        memo[e] = 1 + sum(_se_nodes(a, memo) for a in e.args)
    return memo[e]


def _flint_post(ctx: Ctx, keep: bool = False):
    def post(res):
        elems = list(res)
        out = (sum(Field.size(a) for a in elems), ctx.flint_values(elems))
        return out + ((pickle.dumps([(str(a[0]), str(a[1])) for a in elems]),) if keep else ())
    return post


def _sympy_field_post(ctx: Ctx, thf: TanHalfField):
    def post(res):
        exprs = [thf.to_sympy(F) for F in res]
        exprs = [e.xreplace({sp.tan(a / 2): sp.sin(a) / (1 + sp.cos(a)) for a in ctx.model.angles})
                 for e in exprs]
        size = sum(len(F.numer) + len(F.denom) for F in res)
        return size, ctx.sym_values(exprs)
    return post


# --- operation 1: the Lie-derivative chain ------------------------------------------------

def op_lie(ctx: Ctx) -> None:
    m = ctx.model
    q, f1 = m.q, m.f1
    n = m.n

    def sympy_simp():
        chain = [simp(m.h2)]
        for _ in range(n - 2):
            chain.append(simp(lie_derivative(chain[-1], f1, q)))
        return [simp(m.h1)] + chain

    def sympy_raw():
        chain = [m.h2]
        for _ in range(n - 2):
            chain.append(lie_derivative(chain[-1], f1, q))
        return [m.h1] + chain

    se_q = [se.sympify(s) for s in q]
    se_f = [se.sympify(e) for e in f1]
    se_h1, se_h2 = se.sympify(m.h1), se.sympify(m.h2)

    def se_lie(h, expand):
        out = sum((h.diff(qi) * fi for qi, fi in zip(se_q, se_f, strict=True) if fi != 0),
                  se.Integer(0))
        return se.expand(out) if expand else out

    def symengine(expand):
        def run():
            chain = [se_h2]
            for _ in range(n - 2):
                chain.append(se_lie(chain[-1], expand))
            return [se_h1] + chain
        return run

    thf = TanHalfField(q, m.angles, m.params + m.v)

    def sympy_field():
        thf._cache.clear()
        f = thf.vec(f1)
        chain = [thf.el(m.h2)]
        for _ in range(n - 2):
            chain.append(thf.lie(chain[-1], f))
        return [thf.el(m.h1)] + chain

    F = ctx.F
    qn = [s.name for s in q]

    def flint_field():
        memo: dict = {}
        f = [F.from_sympy(e, memo) for e in f1]
        chain = [F.from_sympy(m.h2, memo)]
        for _ in range(n - 2):
            chain.append(F.lie(chain[-1], f, qn))
        return [F.from_sympy(m.h1, memo)] + chain

    measure(ctx, "lie", "sympy+simp (pipeline)", sympy_simp, _sym_post(ctx, keep=True),
            ref=True, keep="X")
    measure(ctx, "lie", "sympy raw", sympy_raw, _sym_post(ctx))
    measure(ctx, "lie", "symengine raw", symengine(False), _se_post(ctx))
    measure(ctx, "lie", "symengine expand", symengine(True), _se_post(ctx))
    measure(ctx, "lie", "sympy field (TanHalfField)", sympy_field, _sympy_field_post(ctx, thf))
    measure(ctx, "lie", "flint field", flint_field, _flint_post(ctx))


# --- operation 2: det(dT1/dq) -------------------------------------------------------------

def bareiss(M: list[list], zero, one):
    """Fraction-free determinant with exact divisions (rows swapped on a zero pivot)."""
    M = [row[:] for row in M]
    n = len(M)
    sign, prev = 1, one
    for k in range(n - 1):
        if M[k][k] == zero:
            swap = next((i for i in range(k + 1, n) if M[i][k] != zero), None)
            if swap is None:
                return zero
            M[k], M[swap] = M[swap], M[k]
            sign = -sign
        for i in range(k + 1, n):
            for j in range(k + 1, n):
                M[i][j] = (M[i][j] * M[k][k] - M[i][k] * M[k][j]) / prev
        prev = M[k][k]
    return M[n - 1][n - 1] if sign > 0 else -M[n - 1][n - 1]


def op_det(ctx: Ctx) -> None:
    m = ctx.model
    X = sp.Matrix(ctx.X)
    q = m.q
    jac = X.jacobian(q)
    F = ctx.F
    memo: dict = {}
    t0 = time.perf_counter()
    Jf = [[F.from_sympy(jac[i, j], memo) for j in range(m.n)] for i in range(m.n)]
    ctx.t_jac_to_flint = time.perf_counter() - t0
    # common denominator per row: det J = det(P) / prod(row lcm)
    rows, dens = [], []
    for r in Jf:
        lcm = F.one
        for _, d in r:
            lcm = lcm * d / lcm.gcd(d)
        rows.append([a * (lcm / d) for a, d in r])
        dens.append(lcm)

    def flint_det():
        num = bareiss(rows, F.zero, F.one)
        den = F.one
        for d in dens:
            den = den * d
        return [F.norm(num, den)]

    from sympy import ZZ
    from sympy.polys.matrices import DomainMatrix
    from sympy.polys.rings import ring

    R, *_ = ring(F.names, ZZ)
    prow = [[R.from_dict({k: int(c) for k, c in p.to_dict().items()}) for p in r] for r in rows]
    pden = [R.from_dict({k: int(c) for k, c in d.to_dict().items()}) for d in dens]

    def sympy_poly_det():
        dm = DomainMatrix(prow, (m.n, m.n), R.to_domain())
        num = dm.det()
        den = R.one
        for d in pden:
            den = den * d
        g = num.gcd(den)
        return [(num.exquo(g), den.exquo(g))]

    def sympy_poly_post(res):
        (num, den), = res
        a = (F.ctx.from_dict({k: int(c) for k, c in num.items()}),
             F.ctx.from_dict({k: int(c) for k, c in den.items()}))
        return Field.size(a), ctx.flint_values([a])

    se_jac = se.Matrix(X.tolist()).jacobian(se.Matrix([se.sympify(s) for s in q]))

    measure(ctx, "det", "sympy berkowitz+simp", lambda: [simp(jac.det(method="berkowitz"))],
            _sym_post(ctx), ref=True, note="pipeline: simp(jac.det('berkowitz'))")
    measure(ctx, "det", "sympy berkowitz raw", lambda: [jac.det(method="berkowitz")],
            _sym_post(ctx))
    measure(ctx, "det", "symengine det raw", lambda: [se_jac.det()], _se_post(ctx))
    measure(ctx, "det", "sympy DomainMatrix (polys)", sympy_poly_det, sympy_poly_post,
            note="same polynomial matrix as flint; Bareiss + gcd in sympy's sparse rings")
    measure(ctx, "det", "flint Bareiss", flint_det, _flint_post(ctx),
            note=f"from the field Jacobian (conversion {ctx.t_jac_to_flint:.2f} s, not timed)")


# --- operation 3: the products of (12) ------------------------------------------------------

def op_transform(ctx: Ctx) -> None:
    m = ctx.model
    q, S = m.q, m.S
    X = list(ctx.X)
    t0 = time.perf_counter()
    rows_ = [X[0], X[-1]]
    A = sp.Matrix([[simp(lie_derivative(r, S[:, k], q)) for k in range(2)] for r in rows_])
    detA = simp(A.det(method="berkowitz"))
    T2 = inverse(A, detA)
    ctx.t_T2 = time.perf_counter() - t0
    M1, qdot = m.M1, m.qdot
    ctx.T2, ctx.M1 = T2, M1

    def td(T):
        return time_derivative(T, q, qdot)

    se_T2 = se.Matrix(T2.tolist())
    se_M1 = se.Matrix(M1.tolist())
    se_q = [se.sympify(s) for s in q]
    se_qd = [se.sympify(e) for e in qdot]

    def se_td(expand):
        def run():
            out = []
            for e in se_T2:
                d = sum((e.diff(qi) * qi_dot for qi, qi_dot in zip(se_q, se_qd, strict=True)
                         if qi_dot != 0), se.Integer(0))
                out.append(se.expand(d) if expand else d)
            return out
        return run

    def se_m2(expand):
        def run():
            out = se_T2.T * se_M1 * se_T2
            return [se.expand(e) for e in out] if expand else list(out)
        return run

    F = ctx.F
    memo: dict = {}
    fT2 = [[F.from_sympy(T2[i, j], memo) for j in range(2)] for i in range(2)]
    fM1 = [[F.from_sympy(M1[i, j], memo) for j in range(2)] for i in range(2)]
    fqd = [F.from_sympy(e, memo) for e in qdot]
    qn = [s.name for s in q]

    def fmatmul(A_, B_):
        out = []
        for i in range(len(A_)):
            row = []
            for j in range(len(B_[0])):
                acc = (F.zero, F.one)
                for k in range(len(B_)):
                    acc = F.add(acc, F.mul(A_[i][k], B_[k][j]))
                row.append(acc)
            out.append(row)
        return out

    def flint_m2():
        T2t = [[fT2[j][i] for j in range(2)] for i in range(2)]
        return [e for row in fmatmul(fmatmul(T2t, fM1), fT2) for e in row]

    def flint_td():
        return [F.lie(fT2[i][j], fqd, qn) for i in range(2) for j in range(2)]

    measure(ctx, "M2", "sympy+simp (pipeline)", lambda: list(simp_matrix(T2.T * M1 * T2)),
            _sym_post(ctx), ref=True)
    measure(ctx, "M2", "sympy raw", lambda: list(T2.T * M1 * T2), _sym_post(ctx))
    measure(ctx, "M2", "symengine raw", se_m2(False), _se_post(ctx))
    measure(ctx, "M2", "symengine expand", se_m2(True), _se_post(ctx))
    measure(ctx, "M2", "flint field", flint_m2, _flint_post(ctx))
    measure(ctx, "T2dot", "sympy+simp (pipeline)", lambda: list(simp_matrix(td(T2))),
            _sym_post(ctx), ref=True)
    measure(ctx, "T2dot", "sympy raw", lambda: list(td(T2)), _sym_post(ctx))
    measure(ctx, "T2dot", "symengine raw", se_td(False), _se_post(ctx))
    measure(ctx, "T2dot", "symengine expand", se_td(True), _se_post(ctx))
    measure(ctx, "T2dot", "flint field", flint_td, _flint_post(ctx))


# --- operation 4: the normal form of one big entry -------------------------------------------

def op_normal(ctx: Ctx, gt_flint: bool) -> None:
    m = ctx.model
    T2, M1 = ctx.T2, ctx.M1
    raw_m2 = list(T2.T * M1 * T2)
    raw_td = list(time_derivative(T2, m.q, m.qdot))
    F = ctx.F
    for label, pool in (("M2", raw_m2), ("T2dot", raw_td)):
        e = max(pool, key=node_count)
        op = f"nf {label}"
        note = f"biggest raw {label} entry, {node_count(e)} nodes"

        def tn(e=e):
            return [trig_normal(e)]

        def exact_post(res, e=e):
            out = res[0]
            mine = F.from_sympy(out)
            theirs = F.from_sympy(e)
            exact = (mine[0] == theirs[0]) and (mine[1] == theirs[1])
            return node_count(out), (ctx.sym_values([out]), exact)

        def fl(e=e):
            return [F.from_sympy(e)]

        def fl_post(res):
            return Field.size(res[0]), (ctx.flint_values(res), True)

        measure(ctx, op, "trig_normal (sympy)", tn, exact_post, ref=True, note=note)
        r = ctx.rows[-1]
        if r.get("agree") == "reference":
            r["note"] += "; exact: its field image equals flint's fraction" \
                if ctx.ref[op][1] else "; EXACT COMPARISON FAILED"
        finished = r.get("best") is not None
        measure(ctx, op, "flint (to field, gcd)", fl, fl_post, note="canonical fraction in t")
        if gt_flint and finished:   # no second wait for what already timed out
            _ground_types_flint(ctx, op, e)


def _ground_types_flint(ctx: Ctx, op: str, e) -> None:
    """trig_normal in a fresh interpreter with SYMPY_GROUND_TYPES=flint: same result?"""
    with tempfile.TemporaryDirectory() as d:
        src = Path(d) / "in.pkl"
        src.write_bytes(pickle.dumps(sp.srepr(e)))
        code = (
            "import pickle,sys,time\nimport sympy as sp\n"
            "from sympy.external.gmpy import GROUND_TYPES\n"
            "from codegen.symbolic import trig_normal\n"
            f"e = sp.sympify(pickle.loads(open({str(src)!r},'rb').read()))\n"
            "ts=[]\nfor _ in range(3):\n    t0=time.perf_counter(); r=trig_normal(e); "
            f"ts.append(time.perf_counter()-t0)\n    if ts[-1] > {ctx.limit / 3}: break\n"
            "print(GROUND_TYPES); print(ts); print(sp.srepr(r))\n")
        env = dict(os.environ, SYMPY_GROUND_TYPES="flint")
        row = {"K": ctx.K, "op": op, "backend": "trig_normal, ground types flint",
               "note": "SYMPY_GROUND_TYPES=flint, fresh interpreter"}
        try:
            out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                                 text=True, timeout=ctx.limit * 1.5 + 30, check=True).stdout
            gt, ts, rs = out.split("\n", 2)
            times = json.loads(ts)
            r = sp.sympify(eval(rs.strip(), vars(sp)))
            mine = trig_normal(e)
            row.update(best=min(times), times=times, status="ok", size=node_count(r),
                       agree=bool(r == mine), note=row["note"] + f" ({gt}); identical "
                       "expression to the default ground types" if r == mine else
                       row["note"] + f" ({gt}); result differs structurally")
        except subprocess.TimeoutExpired:
            row.update(best=None, times=[], status=f"> {ctx.limit:.0f} s", size=None, agree=None)
        ctx.rows.append(row)
        _print_row(row)


# --- main -------------------------------------------------------------------------------------

def _uptime() -> str:
    return subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()


def _git() -> dict:
    def run(*a):
        return subprocess.run(["git", *a], cwd=ROOT, capture_output=True, text=True).stdout.strip()
    return {"commit": run("rev-parse", "HEAD"), "dirty": bool(run("status", "--porcelain"))}


def ratios(rows: list[dict]) -> list[dict]:
    """best time of each backend / best time of the operation's sympy reference (same run)."""
    out = []
    ref: dict = {}
    for r in rows:   # the first row of each operation is the sympy pipeline's way
        ref.setdefault((r["K"], r["op"]), r)
    for r in rows:
        base = ref[(r["K"], r["op"])]
        if r is base:
            continue
        if base.get("best") is None:
            if r.get("best") is None:
                txt = "neither finished"
            elif base["status"].startswith("> "):
                lim = float(base["status"].split()[1])
                txt = f"> {lim / r['best']:.3g}x faster (reference {base['status']})"
            else:
                txt = f"reference {base['status']}"
        elif r.get("best") is None:
            txt = f"{r['status']} (reference {base['best']:.3g} s)"
        else:
            txt = f"{base['best'] / r['best']:.3g}x faster" if r["best"] < base["best"] else \
                f"{r['best'] / base['best']:.3g}x slower"
        out.append({"K": r["K"], "op": r["op"], "backend": r["backend"],
                    "vs": base["backend"], "ratio": txt})
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="K = 2, 3 only, 45 s limit")
    ap.add_argument("--K", type=int, action="append", help="which K (repeatable)")
    ap.add_argument("--limit", type=float, help="seconds per measurement")
    ap.add_argument("--out", type=Path, default=OUT)
    args = ap.parse_args()
    Ks = args.K or ([2, 3] if args.quick else [2, 3, 4])
    limit = args.limit or (45.0 if args.quick else 90.0)
    meta = {
        "command": " ".join(["python", "bench/symbolic_backends.py", *sys.argv[1:]]),
        "uptime_start": _uptime(), "python": platform.python_version(),
        "sympy": sp.__version__, "symengine": se.__version__, "python_flint": flint.__version__,
        "nhcodegen": codegen.__version__, "cpus": os.cpu_count(), "limit_s": limit,
        "points": f"{N_POINTS} random points mod p = 2^61 - 1", **_git(),
    }
    print(f"sympy {sp.__version__}, symengine {se.__version__}, python-flint "
          f"{flint.__version__}; limit {limit:.0f} s per measurement")
    print(meta["uptime_start"])
    rows: list[dict] = []
    info: dict = {}
    for K in Ks:
        print(f"K = {K} (n = {K + 3})", flush=True)
        ctx = Ctx(K, limit)
        info[K] = {"model_s": round(ctx.t_model, 3), "M1_simp_s": round(ctx.model.t_M1, 3)}
        op_lie(ctx)
        if getattr(ctx, "X", None) is None:
            print("  the sympy chain did not finish: later operations skipped")
            rows += ctx.rows
            continue
        op_det(ctx)
        op_transform(ctx)
        info[K]["T2_inputs_s"] = round(ctx.t_T2, 3)
        op_normal(ctx, gt_flint=True)
        rows += ctx.rows
        print(_uptime(), flush=True)
    meta["uptime_end"] = _uptime()
    print(meta["uptime_end"])
    result = {"meta": meta, "inputs": info, "rows": rows, "ratios": ratios(rows)}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    tmp = args.out.with_suffix(".tmp")
    tmp.write_text(json.dumps(result, indent=1, default=str) + "\n")
    tmp.replace(args.out)
    print(f"\n{'K':>2} {'operation':<9} {'backend':<32} {'best':>10} {'size':>9}  agree  ratio")
    rat = {(r["K"], r["op"], r["backend"]): r["ratio"] for r in result["ratios"]}
    for r in rows:
        best = f"{r['best']:.3f}" if r.get("best") is not None else r["status"]
        print(f"{r['K']:>2} {r['op']:<9} {r['backend']:<32} {best:>10} {str(r.get('size')):>9}"
              f"  {str(r.get('agree'))[:9]:<9} {rat.get((r['K'], r['op'], r['backend']), '')}")
    print(f"\nwritten {args.out}")


if __name__ == "__main__":
    main()
