"""The bundled unicycle reproduces the paper's Section 4, eqs. (57) and (58), exactly."""

import sympy as sp

from codegen.laws.paper import z_form


def _paper_objects(d):
    m0, I0, R, L = (sp.Symbol(n, positive=True) for n in ("m0", "I0", "R", "L"))
    Z = z_form(d).Z  # Z = Ψ T1(q), Ψ = I for the unicycle (n = 3)
    z2 = Z[1]
    z2dot = (Z[1:2, :].jacobian(d.q) * d.S * sp.Matrix(d.v))[0]
    ur1, urd1, urd2 = d.xi[0], d.xidot[0], d.xidot[1]
    M3 = sp.Matrix([[z2**2 * m0 + I0, z2 * m0], [z2 * m0, m0]])
    C3 = sp.Matrix([[z2 * z2dot * m0, 0], [m0 * z2dot, 0]])
    B3 = sp.Matrix([[z2 + L, z2 - L], [1, 1]]) / R
    Phi = sp.Matrix([[z2**2 * urd1 + z2 * urd2 + z2 * z2dot * ur1, urd1],
                     [z2 * urd1 + urd2 + z2dot * ur1, 0]])
    return M3, C3, B3, Phi, (m0, I0)


def _exactly_equal(A, B):
    return all(sp.simplify(e) == 0 for e in (A - B))


def test_transform_is_the_papers(derived):
    d = derived("unicycle")
    x, y, th = d.q
    assert list(d.X) == [th, x * sp.sin(th) - y * sp.cos(th), x * sp.cos(th) + y * sp.sin(th)]
    assert z_form(d).Psi == sp.eye(3)
    u = d.T2.inv() * sp.Matrix(d.v)
    # u1 = v2, u2 = v1 - v2 x2
    assert sp.simplify(u[0] - d.v[1]) == 0
    assert sp.simplify(u[1] - (d.v[0] - d.v[1] * d.X[1])) == 0


def test_eq57_M3_C3_G3_B3(derived):
    d = derived("unicycle")
    M3, C3, B3, _, _ = _paper_objects(d)
    assert _exactly_equal(d.M3, M3)
    assert _exactly_equal(d.C3, C3)
    assert _exactly_equal(d.B3, B3)
    assert d.G3 == sp.zeros(2, 1)


def test_eq58_regressor(derived):
    d = derived("unicycle")
    _, _, _, Phi, theta = _paper_objects(d)
    assert tuple(d.theta) == theta
    assert _exactly_equal(d.Phi, Phi)
    assert d.Y0 == sp.zeros(2, 1)


def test_reduced_dynamics_section4(derived):
    d = derived("unicycle")
    m0, I0, R, L = (sp.Symbol(n, positive=True) for n in ("m0", "I0", "R", "L"))
    assert d.M1 == sp.Matrix([[m0, 0], [0, I0]])
    assert d.C1 == sp.zeros(2, 2)
    assert _exactly_equal(d.B1, sp.Matrix([[1, 1], [L, -L]]) / R)


def test_every_property_check_passes(derived):
    d = derived("unicycle")
    assert d.ok, d.report()
    names = {c.name for c in d.checks}
    assert "Mdot3 - 2 C3 skew-symmetric" in names
