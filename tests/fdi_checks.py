"""Checks every synthesised residual filter must pass (shared by the tests)."""
import numpy as np
import sympy as sp

from codegen.fdi.analysis import fault_signature
from codegen.fdi.polymatrix import is_hurwitz


def numeric_subs(model):
    return {sym: val for sym, val in zip(model.symbols, model.generic_values())}


def assert_exact_decoupling(filt, symbolic=True):
    """Q [Gu Gd Gf_0; I 0 0] = 0 and Q [Gf; 0] = Rf, exactly and on a frequency grid."""
    m = filt.model
    s = filt.s
    Q = filt.Q
    Qy, Qu = Q[:, :m.p], Q[:, m.p:]
    zero_faults = [j for j, x in enumerate(filt.spec) if not x]
    G = m.G
    blocks = [Qy * m.Gu + Qu if m.mu else None, Qy * m.Gd if m.md else None]
    blocks += [Qy * m.Gf[:, j] for j in zero_faults]
    blocks = [b for b in blocks if b is not None]
    if symbolic:
        for b in blocks:
            assert all(sp.cancel(sp.together(e)) == 0 for e in b), (filt.name, b)
        diff = (Qy * m.Gf - filt.Rf).applyfunc(lambda e: sp.cancel(sp.together(e)))
        assert all(e == 0 for e in diff), (filt.name, diff)
    subs = numeric_subs(m)
    fQ = sp.lambdify(s, Q.subs(subs), "numpy")
    fG = sp.lambdify(s, G.subs(subs), "numpy")
    for w in np.logspace(-2, 4, 25):
        Qw = np.atleast_2d(np.asarray(fQ(1j * w), dtype=complex))
        Gw = np.atleast_2d(np.asarray(fG(1j * w), dtype=complex))
        Qyw, Quw = Qw[:, :m.p], Qw[:, m.p:]
        parts = []
        if m.mu:
            parts.append(Qyw @ Gw[:, :m.mu] + Quw)
        if m.md:
            parts.append(Qyw @ Gw[:, m.mu:m.mu + m.md])
        for j in zero_faults:
            parts.append(Qyw @ Gw[:, m.mu + m.md + j:m.mu + m.md + j + 1])
        scale = 1 + np.abs(Qw).max() * max(1.0, np.abs(Gw).max())
        for part in parts:
            assert np.abs(part).max() <= 1e-9 * scale, (filt.name, w, part)


def assert_proper_stable(filt):
    num, den = filt.numeric()
    assert all(len(n) <= len(den) for n in num), filt.name
    roots = np.roots(den) if len(den) > 1 else np.array([])
    assert np.all(roots.real < 0), (filt.name, roots)
    subs = {sym: p.value for sym, p in filt.model.parameters.items() if p.value is not None}
    exact = [sp.sympify(c, strict=True).subs(subs) for c in filt.denominator]
    if all(c.is_Rational for c in exact):      # exact Routh test: a root on the imaginary axis fails
        assert is_hurwitz(exact), (filt.name, exact)
    assert filt.order == len(den) - 1


def assert_signature(bank, spec):
    sig = fault_signature(bank)
    assert sig.tolist() == [list(r) for r in spec], sig


def assert_unit_dc(filt):
    """The first detected fault with nonzero DC gain has Rf(0) = 1."""
    subs = numeric_subs(filt.model)
    for j, x in enumerate(filt.spec):
        if x:
            val = sp.nsimplify(filt.Rf[j].subs(filt.s, 0).subs(subs))
            if val != 0:
                assert val == 1, (filt.name, val)
                return
