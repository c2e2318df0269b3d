"""Two-angle gimbal kinematics: an actuator's stroke as a polynomial in the
deflections, closed form in the geometry (the input map of the beta reading).

Nozzle attitude ``R = R_y(beta_p) R_x(beta_y)``; actuator ``k`` joins the
vehicle anchor ``a_k = p_k + (0, 0, l_0)`` to the nozzle point ``R p_k``,
``p_pitch = (L_a, 0, -h)``, ``p_yaw = (0, -L_a, -h)`` (``h``: attach points
below the gimbal plane, ``l_0``: neutral actuator length; m). Its stroke
``s_k = |R p_k - a_k| - l_0``, divided by ``L_a`` and expanded to third order
in the own axis's deflection ``x`` and the other's ``o`` (rad)::

    s / L_a = x + c_2 (x^2 + o^2) + c_3 x^3 + c_12 x o^2 + O(4)
    c_2  = -h (l_0 - h) / (2 L_a l_0)
    c_3  = -(l_0^2 - 3 h l_0 + 3 h^2) / (6 l_0^2)
    c_12 = -h^2 / (2 l_0^2)          (pitch: its rotation is applied last)
    c_12 = -(l_0 - h)^2 / (2 l_0^2)  (yaw)

The linear synthesis model reads the stroke as ``L_a beta``; mapping the
beta reading through this polynomial gives it the stroke it should read
(``[fdi.input_maps]``). Over +-9.5 deg on both axes of the Fly Safe
geometry the truncation leaves 0.09 / 0.22 mrad (pitch / yaw) of the
8.1 / 9.5 mrad the linear model misses (tests/test_input_maps.py).
"""
from __future__ import annotations

AXES = ("pitch", "yaw")


def stroke_map(axis, L_a, h, l_0):
    """Input-map terms ``[(c, p, q), ...]`` of ``s / L_a`` on ``axis`` ("pitch"
    or "yaw"): coefficient of ``x^p o^q``; lengths in m, ``0 <= h < l_0``, ``L_a > 0``.
    Numbers give numbers; a positive sympy symbol ``L_a`` and exact ``h``,
    ``l_0`` give the closed forms (:func:`stroke_terms`)."""
    if axis not in AXES:
        raise ValueError(f"axis {axis!r}: the gimbal has {AXES}")
    if not (L_a > 0 and 0 <= h < l_0):
        raise ValueError(f"geometry L_a = {L_a}, h = {h}, l_0 = {l_0}: needs L_a > 0 and 0 <= h < l_0")
    c2 = -h * (l_0 - h) / (2 * L_a * l_0)
    c3 = -(l_0 ** 2 - 3 * h * l_0 + 3 * h ** 2) / (6 * l_0 ** 2)
    c12 = -(h if axis == "pitch" else l_0 - h) ** 2 / (2 * l_0 ** 2)
    return [(c2, 2, 0), (c2, 0, 2), (c3, 3, 0), (c12, 1, 2)]


def stroke_terms(axis, symbols, geometry):
    """The ``gimbal_stroke`` derivation of ``[fdi.input_maps]``
    (:func:`codegen.discrete.input_maps.map_expressions`): :func:`stroke_map`
    with the axis's lever-arm symbol ``L_a`` and the exact ``geometry``
    ``{"h": ..., "l_0": ...}`` (m): c_2 follows L_a, c_3 and c_12 only the
    geometry."""
    missing = sorted({"h", "l_0"} - set(geometry)) + (["L_a (a parameter of the banks)"] if "L_a" not in symbols
                                                      else [])
    if missing:
        raise ValueError(f"gimbal_stroke needs {missing}")
    extra = sorted(set(geometry) - {"h", "l_0"})
    if extra:
        raise ValueError(f"gimbal_stroke: unknown geometry {extra}; it takes h and l_0 (m)")
    return stroke_map(axis, symbols["L_a"], geometry["h"], geometry["l_0"])


#: the input-map derivations of the Fly Safe application, by their configuration name
DERIVATIONS = {"gimbal_stroke": stroke_terms}
