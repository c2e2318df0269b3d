"""The synthesis model: an LTI system with named control, disturbance, fault
and output signals,

    y(s) = Gu(s) u(s) + Gd(s) d(s) + Gf(s) f(s),

given as a state space (A, [Bu Bd Bf], C, [Du Dd Df]), a descriptor state
space (``E x' = A x + B v`` with ``E`` singular: algebraic equations), or
as a transfer matrix, with entries that are numbers or sympy expressions of named physical
parameters. Floats are taken as the exact rationals their decimal text says
(0.1 is 1/10), so every later computation is exact.

A descriptor model, or a transfer matrix with improper entries, is held
as ``G(s) = C (sI - A)^-1 B + D + D_1 s + ... + D_q s^q``: a controllable
realisation of its proper part plus the polynomial feedthrough
:attr:`FDIModel.feedthrough` ``(D_1, ..., D_q)`` (empty for a proper model,
whose path is unchanged).
"""
from __future__ import annotations

import random
from dataclasses import dataclass
from functools import cached_property

import sympy as sp

from codegen.fdi.errors import ModelError
from codegen.fdi.expressions import checked_entries, parse_expression
from codegen.fdi.polymatrix import parameter_domain
from codegen.fdi.realisation import (descriptor_transfer, domain_matrix, rational_matrix, realisation,
                                     ss_polynomial_form)

__all__ = ["FDIModel", "ModelError", "Parameter", "Signal", "exact"]


@dataclass(frozen=True)
class Signal:
    """A named signal with its SI unit.

    For an output, ``source`` names the physical sensor it comes from and
    ``source_tf`` (an expression in ``s``) is the firmware preprocessing
    from that sensor's reading to this signal; a signal is its own source
    with ``source_tf = 1`` unless told otherwise. A sensor fault on the
    source therefore reaches this signal through ``source_tf``.
    """

    name: str
    unit: str = "-"
    description: str = ""
    source: str | None = None
    source_tf: sp.Expr = sp.Integer(1)

    @property
    def sensor(self) -> str:
        return self.source or self.name


@dataclass(frozen=True)
class Parameter:
    """A physical parameter: sympy symbol, value (exact rational or None), unit."""

    symbol: sp.Symbol
    value: sp.Rational | None = None
    unit: str = "-"
    description: str = ""


def exact(value, where="value"):
    """Exact sympy form of a number or expression (floats by their decimal text)."""
    if isinstance(value, bool):
        raise ModelError(f"{where}: a boolean is not a number")
    if isinstance(value, float):
        if value != value or value in (float("inf"), float("-inf")):
            raise ModelError(f"{where}: {value!r} is not a finite number")
        return sp.Rational(repr(value))
    if isinstance(value, int):
        return sp.Integer(value)
    if isinstance(value, str):
        expr = parse_expression(value, None, where, error=ModelError)   # never sympify text: it evals
    else:
        try:
            expr = sp.sympify(value, strict=True)
        except (sp.SympifyError, TypeError) as exc:
            raise ModelError(f"{where}: cannot read {value!r} as a number or expression") from exc
    if expr.has(sp.nan, sp.oo, -sp.oo, sp.zoo):
        raise ModelError(f"{where}: {value!r} is not a finite number")
    if expr.has(sp.Float):
        expr = sp.nsimplify(expr, rational=True)
    return expr


def _signals(spec, count, prefix, where):
    if spec is None:
        return tuple(Signal(f"{prefix}{i + 1}") for i in range(count))
    out = []
    for item in spec:
        out.append(item if isinstance(item, Signal) else Signal(str(item)))
    if len(out) != count:
        raise ModelError(f"{where}: {len(out)} names given for {count} signals")
    return tuple(out)


def _matrix(value, rows, cols, where):
    """A sympy Matrix of the given shape from nested lists, numpy arrays or Matrix."""
    if value is None:
        return sp.zeros(rows, cols)
    try:
        m = _user_matrix(value)
    except Exception as exc:  # sympy raises many types on ragged input
        raise ModelError(f"{where}: not a matrix ({exc})") from exc
    if m.shape == (rows, 1) and cols == 1 or m.shape == (rows, cols):
        pass
    elif rows * cols == 0 and 0 in m.shape:
        m = sp.zeros(rows, cols)
    else:
        raise ModelError(f"{where}: shape {m.shape[0]}x{m.shape[1]}, expected {rows}x{cols}")
    return m.applyfunc(lambda e: exact(e, where))


def _user_matrix(value):
    """``sympy.Matrix`` of a user's value, its text entries read by the checked
    grammar first (``sympy.Matrix`` would ``eval`` a string entry)."""
    if isinstance(value, sp.MatrixBase):
        return sp.Matrix(value)
    return sp.Matrix(checked_entries(value, "matrix entry", ModelError))


def _columns(matrix):
    return 0 if matrix is None else _user_matrix(matrix).shape[1]


class FDIModel:
    """LTI synthesis model ``y = Gu u + Gd d + Gf f`` with named signals.

    Build it with :meth:`from_ss`, :meth:`from_tf` or :meth:`from_control`.
    ``G`` is the p x (mu + md + mf) transfer matrix ``[Gu Gd Gf]``.
    Optional noise inputs ``w`` (``y += Gw w``) are neither decoupled nor
    detected: exact synthesis ignores them, and the performance analysis
    measures how much of them reaches each residual (``Gw``).
    """

    def __init__(self, *, name, s, outputs, controls, disturbances, faults,
                 parameters, G=None, ss=None, states=(), description="", noise=(),
                 Gw=None, noise_ss=None, feedthrough=(), descriptor=None):
        self.name = name
        self.description = description
        self.s = s
        self.outputs = tuple(outputs)
        self.controls = tuple(controls)
        self.disturbances = tuple(disturbances)
        self.faults = tuple(faults)
        self.noise = tuple(noise)
        self._Gw = Gw  # p x mw transfer matrix (from_tf) or None
        self._noise_ss = noise_ss  # (Bw, Dw) on the model's state space (from_ss) or None
        self.states = tuple(states)
        self.parameters = dict(parameters)  # Symbol -> Parameter
        self._G = G
        # (A, B, C, D) with B, D columns [u d f]; a transfer matrix gets a
        # controllable realisation (of its proper part), which the
        # parity-space synthesis needs; the polynomial part rides along
        if ss is None:
            ss, feedthrough = realisation(G, s)
        self.ss = ss
        self.feedthrough = tuple(feedthrough)  # (D_1, ..., D_q): G += sum D_k s^k
        # (E, A, B, C, D) as given for a descriptor model (B, D columns [u d f]), else None
        self.descriptor = descriptor
        names = [sig.name for sig in self.outputs + self.controls + self.disturbances + self.faults
                 + self.noise]
        dup = {n for n in names if names.count(n) > 1}
        if dup:
            raise ModelError(f"model {name!r}: signal names used twice: {sorted(dup)}")
        if not self.outputs:
            raise ModelError(f"model {name!r}: no outputs")
        if not self.faults:
            raise ModelError(f"model {name!r}: no fault inputs (role 'fault')")
        free = self._free_symbols() - {s}
        unknown = free - set(self.parameters)
        for sym in sorted(unknown, key=str):
            self.parameters[sym] = Parameter(sym)

    # ----------------------------------------------------------- constructors
    @classmethod
    def from_ss(cls, A, Bu, Bd, Bf, C, Du=None, Dd=None, Df=None, *, name="model",
                states=None, outputs=None, controls=None, disturbances=None, faults=None,
                parameters=None, s=None, description="", Bw=None, Dw=None, noise=None, E=None):
        """State-space model ``E x' = A x + Bu u + Bd d + Bf f + Bw w``,
        ``y = C x + Du u + Dd d + Df f + Dw w``.

        Entries are numbers or sympy expressions; ``Bu``/``Bd``/``Bw`` may be
        None when there are no controls/disturbances/noise inputs (then
        their D blocks too). ``E`` None is the identity. A singular ``E``
        (a descriptor model: its zero rows are algebraic equations) must
        give a regular pencil, ``det(sE - A)`` not identically zero, else
        :class:`ModelError`; the model then holds the exact transfer matrix
        ``C (sE - A)^-1 B + D``, which may be improper (a polynomial part).
        The noise part ``Gw`` must be proper.
        """
        A = _matrix(A, *_user_matrix(A).shape, "A") if A is not None and _user_matrix(A).shape[0] else sp.zeros(0, 0)
        n = A.shape[0]
        if A.shape[0] != A.shape[1]:
            raise ModelError(f"A: shape {A.shape[0]}x{A.shape[1]} is not square")
        Cm = _user_matrix(C)
        p = Cm.shape[0]
        mu = _columns(Bu) if Bu is not None else (_columns(Du) if Du is not None else 0)
        md = _columns(Bd) if Bd is not None else (_columns(Dd) if Dd is not None else 0)
        mf = _columns(Bf) if Bf is not None else _columns(Df)
        Cm = _matrix(C, p, n, "C")
        Bu = _matrix(Bu, n, mu, "Bu")
        Bd = _matrix(Bd, n, md, "Bd")
        Bf = _matrix(Bf, n, mf, "Bf")
        Du = _matrix(Du, p, mu, "Du")
        Dd = _matrix(Dd, p, md, "Dd")
        Df = _matrix(Df, p, mf, "Df")
        mw = _columns(Bw) if Bw is not None else _columns(Dw)
        noise_ss = (_matrix(Bw, n, mw, "Bw"), _matrix(Dw, p, mw, "Dw")) if mw else None
        s = s or sp.Symbol("s")
        B = Bu.row_join(Bd).row_join(Bf) if n else sp.zeros(0, mu + md + mf)
        D = Du.row_join(Dd).row_join(Df)
        states = _signals(states, n, "x", "states")
        if E is not None:
            Em = _matrix(E, n, n, "E")
            if Em != sp.eye(n):
                return cls._from_descriptor(Em, A, B, Cm, D, noise_ss, s, states=states, name=name,
                                            description=description, outputs=outputs,
                                            controls=controls, disturbances=disturbances,
                                            faults=faults, noise=noise, parameters=parameters,
                                            mu=mu, md=md)
        return cls(name=name, s=s, description=description,
                   states=states,
                   outputs=_signals(outputs, p, "y", "outputs"),
                   controls=_signals(controls, mu, "u", "controls"),
                   disturbances=_signals(disturbances, md, "d", "disturbances"),
                   faults=_signals(faults, mf, "f", "faults"),
                   noise=_signals(noise, mw, "w", "noise"), noise_ss=noise_ss,
                   parameters=_parameters(parameters), ss=(A, B, Cm, D))

    @classmethod
    def _from_descriptor(cls, E, A, B, C, D, noise_ss, s, *, states, mu, md, parameters, **names):
        """The model of a singular-E descriptor: its exact transfer matrix
        ``C (sE - A)^-1 B + D`` (proper part realised, polynomial part kept)."""
        params = _parameters(parameters)
        values = {sym: par.value for sym, par in params.items() if par.value is not None}
        Bw, Dw = noise_ss if noise_ss is not None else (sp.zeros(A.shape[0], 0), sp.zeros(D.shape[0], 0))
        m, mw = B.shape[1], Bw.shape[1]
        G_all = descriptor_transfer(E, A, B.row_join(Bw), C, D.row_join(Dw), s, values,
                                    [x.name for x in states])
        G, Gw = G_all[:, :m], G_all[:, m:]
        for i, j in ((i, j) for i in range(Gw.shape[0]) for j in range(mw)):
            num, den = sp.fraction(sp.cancel(Gw[i, j]))
            if sp.degree(num, s) > sp.degree(den, s):
                raise ModelError(f"noise input {j} reaches output {i} through the improper "
                                 f"{Gw[i, j]}: noise inputs must enter through proper transfer functions")
        (Ar, Br, Cr, Dr), feed = realisation(G_all if mw else G, s)
        ss = (Ar, Br[:, :m], Cr, Dr[:, :m])
        feed = tuple(F[:, :m] for F in feed)
        noise_r = (Br[:, m:], Dr[:, m:]) if mw else None
        p = C.shape[0]
        return cls(name=names["name"], s=s, description=names["description"],
                   outputs=_signals(names["outputs"], p, "y", "outputs"),
                   controls=_signals(names["controls"], mu, "u", "controls"),
                   disturbances=_signals(names["disturbances"], md, "d", "disturbances"),
                   faults=_signals(names["faults"], m - mu - md, "f", "faults"),
                   noise=_signals(names["noise"], mw, "w", "noise"), noise_ss=noise_r,
                   parameters=params, G=G, ss=ss, feedthrough=feed,
                   descriptor=(E, A, B, C, D))

    @classmethod
    def from_tf(cls, Gu, Gd, Gf, s, *, name="model", outputs=None, controls=None,
                disturbances=None, faults=None, parameters=None, description="", Gw=None,
                noise=None):
        """Transfer-matrix model; ``Gu``/``Gd``/``Gw`` may be None (no
        controls/disturbances/noise inputs)."""
        Gf = _user_matrix(Gf)
        p = Gf.shape[0]
        blocks = []
        for label, M in (("Gu", Gu), ("Gd", Gd), ("Gf", Gf), ("Gw", Gw)):
            if M is None:
                blocks.append(sp.zeros(p, 0))
                continue
            M = _user_matrix(M)
            if M.shape[0] != p and not (M.shape[1] == 0):
                raise ModelError(f"{label}: {M.shape[0]} rows, but Gf has {p} outputs")
            blocks.append(_matrix(M, p, M.shape[1], label))
        G = blocks[0].row_join(blocks[1]).row_join(blocks[2])
        M = blocks[3]
        for i, j in ((i, j) for i in range(p) for j in range(M.shape[1])):
            num, den = sp.fraction(sp.cancel(sp.together(M[i, j])))
            if sp.degree(num, s) > sp.degree(den, s):
                raise ModelError(f"Gw[{i},{j}] = {M[i, j]} is not proper in {s}: noise inputs "
                                 "must reach the outputs through proper transfer functions")
        mu, md = blocks[0].shape[1], blocks[1].shape[1]
        return cls(name=name, s=s, description=description,
                   outputs=_signals(outputs, p, "y", "outputs"),
                   controls=_signals(controls, mu, "u", "controls"),
                   disturbances=_signals(disturbances, md, "d", "disturbances"),
                   faults=_signals(faults, Gf.shape[1], "f", "faults"),
                   noise=_signals(noise, blocks[3].shape[1], "w", "noise"),
                   Gw=blocks[3] if blocks[3].shape[1] else None,
                   parameters=_parameters(parameters), G=G)

    @classmethod
    def from_control(cls, system, *, controls=(), disturbances=(), faults, outputs=None,
                     name="model", description=""):
        """From a ``control.StateSpace`` or ``control.TransferFunction``.

        The system's inputs are taken in the order controls, disturbances,
        faults (names given by the three lists).
        """
        import control

        m = len(controls) + len(disturbances) + len(faults)
        if system.ninputs != m:
            raise ModelError(f"the system has {system.ninputs} inputs, "
                             f"{m} names given (controls + disturbances + faults)")
        mu, md = len(controls), len(disturbances)
        if isinstance(system, control.StateSpace) and not system.isdtime(strict=True):
            A, B, C, D = (sp.Matrix(system.A.tolist()), sp.Matrix(system.B.tolist()),
                          sp.Matrix(system.C.tolist()), sp.Matrix(system.D.tolist()))
            n = A.shape[0]
            cols = lambda M, a, b: M[:, a:b] if M.shape[1] else M
            return cls.from_ss(A, cols(B, 0, mu) if mu else None, cols(B, mu, mu + md) if md else None,
                               cols(B, mu + md, m), C, cols(D, 0, mu) if mu else None,
                               cols(D, mu, mu + md) if md else None, cols(D, mu + md, m),
                               name=name, outputs=outputs, controls=controls,
                               disturbances=disturbances, faults=faults,
                               states=[f"x{i + 1}" for i in range(n)], description=description)
        if isinstance(system, control.TransferFunction) and not system.isdtime(strict=True):
            s = sp.Symbol("s")
            G = sp.Matrix(system.noutputs, m, lambda i, j: sp.Poly(
                [exact(float(c)) for c in system.num[i][j]], s).as_expr() / sp.Poly(
                [exact(float(c)) for c in system.den[i][j]], s).as_expr())
            return cls.from_tf(G[:, :mu] if mu else None, G[:, mu:mu + md] if md else None,
                               G[:, mu + md:], s, name=name, outputs=outputs, controls=controls,
                               disturbances=disturbances, faults=faults, description=description)
        raise ModelError("from_control takes a continuous-time control.StateSpace or TransferFunction")

    # -------------------------------------------------------------- structure
    @property
    def p(self):
        return len(self.outputs)

    @property
    def mu(self):
        return len(self.controls)

    @property
    def md(self):
        return len(self.disturbances)

    @property
    def mf(self):
        return len(self.faults)

    @property
    def mw(self):
        return len(self.noise)

    @property
    def noise_names(self):
        return [w.name for w in self.noise]

    @cached_property
    def Gw(self):
        """The p x mw noise transfer matrix (``C (sI - A)^-1 Bw + Dw`` for a state space)."""
        if self._Gw is not None:
            return self._Gw
        if self._noise_ss is None:
            return sp.zeros(self.p, 0)
        A, _, C, _ = self.ss
        Bw, Dw = self._noise_ss
        if A.shape[0] == 0:
            return Dw
        return rational_matrix(*ss_polynomial_form(A, Bw, C, Dw, self.domain), self.domain, self.s)

    @property
    def fault_names(self):
        return [f.name for f in self.faults]

    @property
    def filter_inputs(self):
        """Names of a residual filter's inputs, ordered [y; u]."""
        return [sig.name for sig in self.outputs + self.controls]

    @property
    def symbols(self):
        """Parameter symbols, sorted by name (the order of every value tuple)."""
        return tuple(sorted(self.parameters, key=str))

    @property
    def values(self):
        """Parameter values as a tuple in :attr:`symbols` order (None when unset)."""
        return tuple(self.parameters[sym].value for sym in self.symbols)

    def generic_values(self, seed=0):
        """Configured values, with seeded random positive rationals for unset ones."""
        rng = random.Random(seed)
        return tuple(v if v is not None else sp.Rational(rng.randint(11, 97), rng.randint(7, 31))
                     for v in self.values)

    def configured_subs(self):
        """``{symbol: value}`` of the parameters that have a configured value."""
        return {sym: par.value for sym, par in self.parameters.items() if par.value is not None}

    def generic_subs(self, seed=0):
        """``{symbol: value}`` of every parameter: :meth:`generic_values` by symbol."""
        return dict(zip(self.symbols, self.generic_values(seed)))

    def fault_index(self, name):
        try:
            return self.fault_names.index(name)
        except ValueError:
            raise ModelError(f"model {self.name!r} has no fault {name!r}; faults: {self.fault_names}")

    def _free_symbols(self):
        mats = list(self.ss) + ([self._G] if self._G is not None else [])
        mats += [self._Gw] if self._Gw is not None else list(self._noise_ss or ())
        out = set()
        for M in mats:
            out |= M.free_symbols
        return out

    @cached_property
    def domain(self):
        return parameter_domain(self.symbols)

    @cached_property
    def polynomial_form(self):
        """(den, N): ``[Gu Gd Gf] = N(s) / den(s)``, den = det(sI - A), ascending."""
        return ss_polynomial_form(*self.ss, self.domain)

    @cached_property
    def state_space_domain(self):
        """(A, B, C, D) as DomainMatrix over :attr:`domain`."""
        return tuple(domain_matrix(M, self.domain) for M in self.ss)

    @property
    def is_proper(self):
        """False when [Gu Gd Gf] has a polynomial part of degree >= 1 (improper)."""
        return not self.feedthrough

    @cached_property
    def feedthrough_domain(self):
        """``(D_0, D_1, ..., D_q)`` as DomainMatrix: ``D(s) = sum_k D_k s^k``."""
        return (self.state_space_domain[3],) + tuple(domain_matrix(M, self.domain)
                                                    for M in self.feedthrough)

    @property
    def degree_bound(self):
        """Upper bound of the least order of a residual filter: the state
        dimension, plus for an improper model the McMillan degree bound of
        the polynomial part (sum of its column degrees) and its degree q
        (a proper filter's denominator must also cover ``Q [Gf; 0]``)."""
        n = self.ss[0].shape[0]
        if not self.feedthrough:
            return n
        q = len(self.feedthrough)
        cols = sum(max((k + 1 for k, F in enumerate(self.feedthrough) if any(F[:, j])), default=0)
                   for j in range(self.feedthrough[0].shape[1]))
        return n + cols + q

    @cached_property
    def G(self):
        """The transfer matrix [Gu Gd Gf] as a sympy Matrix of rational functions of s."""
        if self._G is not None:
            return self._G
        G = rational_matrix(*self.polynomial_form, self.domain, self.s)
        for k, F in enumerate(self.feedthrough, start=1):
            G = (G + F * self.s**k).applyfunc(sp.cancel)
        return G

    def block(self, role):
        """Gu, Gd or Gf as a sympy Matrix."""
        a = {"control": 0, "disturbance": self.mu, "fault": self.mu + self.md}[role]
        b = {"control": self.mu, "disturbance": self.mu + self.md, "fault": self.G.shape[1]}[role]
        return self.G[:, a:b]

    @property
    def Gu(self):
        return self.block("control")

    @property
    def Gd(self):
        return self.block("disturbance")

    @property
    def Gf(self):
        return self.block("fault")

    def sensor_fault_output(self, fault):
        """Index of the output a fault adds to directly (a sensor fault), else None."""
        j = self.mu + self.md + self.fault_index(fault)
        col = self.G[:, j]
        hits = [i for i in range(self.p) if col[i] != 0]
        if len(hits) == 1 and sp.simplify(col[hits[0]] - 1) == 0:
            return hits[0]
        return None

    def with_values(self, values):
        """A copy with parameter values replaced (dict of name or Symbol -> number)."""
        params = dict(self.parameters)
        by_name = {str(k): k for k in params}
        for key, val in values.items():
            sym = by_name.get(str(key))
            if sym is None:
                raise ModelError(f"model {self.name!r} has no parameter {key!r}")
            old = params[sym]
            params[sym] = Parameter(sym, exact(val, f"parameter {key}"), old.unit, old.description)
        clone = object.__new__(FDIModel)
        clone.__dict__.update({k: v for k, v in self.__dict__.items()
                               if k not in ("domain", "polynomial_form", "G", "degree_bound", "Gw",
                                            "feedthrough_domain")})
        clone.parameters = params
        for k in ("polynomial_form", "G", "degree_bound", "domain", "Gw"):
            if k in self.__dict__:
                clone.__dict__[k] = self.__dict__[k]
        return clone

    def noise_as_disturbances(self):
        """The same plant with the noise inputs appended to the disturbances
        (to be decoupled exactly), on the same realisation; None without noise."""
        if not self.mw:
            return None
        mu, md = self.mu, self.md
        keep = dict(name=self.name, outputs=self.outputs, controls=self.controls,
                    disturbances=self.disturbances + self.noise, faults=self.faults,
                    parameters=self.parameters, description=self.description)
        if self._noise_ss is not None and self.descriptor is None:
            A, B, C, D = self.ss
            Bw, Dw = self._noise_ss
            cols = lambda M, a, b: M[:, a:b]
            return FDIModel.from_ss(A, cols(B, 0, mu), cols(B, mu, mu + md).row_join(Bw),
                                    cols(B, mu + md, B.shape[1]), C, cols(D, 0, mu),
                                    cols(D, mu, mu + md).row_join(Dw), cols(D, mu + md, D.shape[1]),
                                    states=self.states, s=self.s, **keep)
        return FDIModel.from_tf(self.Gu if mu else None, self.Gd.row_join(self.Gw), self.Gf, self.s,
                                **keep)

    def __repr__(self):
        return (f"FDIModel({self.name!r}: {self.p} outputs, {self.mu} controls, "
                f"{self.md} disturbances, {self.mf} faults"
                + (f", {self.mw} noise inputs" if self.mw else "")
                + f", order <= {self.degree_bound})")


def _parameters(spec):
    """Parameter table from a dict ``name or Symbol -> value | (value, unit[, description]) | Parameter``."""
    out = {}
    for key, val in (spec or {}).items():
        sym = key if isinstance(key, sp.Symbol) else sp.Symbol(str(key))
        if isinstance(val, Parameter):
            out[sym] = val
            continue
        unit, desc = "-", ""
        if isinstance(val, tuple):
            val, unit, *rest = val
            desc = rest[0] if rest else ""
        out[sym] = Parameter(sym, None if val is None else exact(val, f"parameter {key}"), unit, desc)
    return out
