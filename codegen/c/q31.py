"""The q31 C project of a :class:`~codegen.discrete.qformats.FixedDesign`:
the float32 template variables (:func:`codegen.c.float32.context`) with the
Q formats, shifts and integer coefficients of the fixed-point realisation."""
from __future__ import annotations

from codegen.c.common import environment
from codegen.c.float32 import context, design_json, monomials
from codegen.discrete.qformats import QSection, QShare, section_table


def _adapt_row(u):
    """``[b, a, b_r]`` mantissas of an adaptive term (a QSection), ``[m, 0, 0]``
    of a shared one (a QShare), zeros for a fixed threshold."""
    if u is None:
        return [0, 0, 0]
    if isinstance(u, QShare):
        return [u.mantissa, 0, 0]
    return [u.b[0][0], u.a[0], u.b[1][0] if len(u.b) > 1 else 0]


def c_scale(value):
    """An SI scale as a C double literal (``%.17g`` round-trips a float64)."""
    text = "%.17g" % float(value)
    return text if any(ch in text for ch in ".e") else text + ".0"


def real_values(mantissas, post, gain=1.0):
    """``"v0, v1, ..."``: the real value ``m 2^post / 2^31 * gain`` of each Q31
    mantissa (``gain`` = output scale / input scale: the SI coefficient it realises)."""
    return ", ".join("%.9g" % (m * 2.0 ** (post - 31) * gain) for m in mantissas)


def render_fixed(fixed, config_file="configs/fly_safe.toml", units=None, report=None, tool="generate-firmware"):
    """``{file name: text}`` of the q31 project: ``<prefix>.h/.c``, Makefile and
    (with ``report``, extra template variables) ``report.md``."""
    design = fixed.design
    base = context(design, config_file, units, tool)
    prefix = base["prefix"] + "_q31"
    ctx = dict(base, prefix=prefix, PREFIX=prefix.upper(), sample_t="int32_t", inline_kernels=False,
               noise_field="noise_shift",
               partner_gains=[],          # q31 has no on-target update: its partner gains stay literals
               rounding=fixed.settings.rounding,
               round_nearest=int(fixed.settings.rounding == "nearest"),
               step_indent=" " * len(f"void {prefix}_step("), batch_indent=" " * len(f"void {prefix}_batch("),
               batch_step_indent=" " * len(f"        {prefix}_step("))
    ax0 = fixed.axes[0]
    ctx["raw_inputs"] = [dict(r, name=i.name, shift=i.shift, lsb=c_scale(i.lsb)) for r, i in zip(base["raw_inputs"], fixed.inputs)]
    ctx["signals"] = [dict(s, scale=c_scale(v)) for s, v in zip(base["signals"], fixed.signal_scales())]
    ctx["derived"] = [dict(d, ext=int(q.kernel == "32x64"), map_shift=q.map_shift,
                           map=d["map"] and dict(d["map"], monomials=monomials(
                               x.section.terms, lambda a, b: f"q31_mul({a}, {b})")))
                      for d, q, x in zip(base["derived"], ax0.derived, design.axes[0].chain.derived)]
    ctx["partners"] = [dict(p, axes=[dict(a, readings=[dict(r, mantissa=m, post=post)
                                                         for r, (m, post) in zip(a["readings"], q.partner_q)])
                                     for a, q in zip(p["axes"], (next(x for x in fax.derived if x.name == p["name"])
                                                                 for fax in fixed.axes))])
                       for p in base["partners"]]
    if any(isinstance(u, QSection) and u.kernel != "q31" for fax in fixed.axes for u in fax.adaptive):
        raise ValueError("an adaptive threshold term on the 32x64 kernel: the batch's thresholds output "
                         "reads the term from its q31 state (y1 = y)")
    ctx["residuals"] = [dict(r, ext=int(q.kernel == "32x64"), scale=c_scale(q.scale),
                             adapt_ext=int(isinstance(u, QSection) and u.kernel == "32x64"),
                             noise=r["noise"] and dict(r["noise"], arg=f"{r['noise']['shift']}u",
                                                       weight_text=f"shift {r['noise']['shift']}"))
                        for r, q, u in zip(base["residuals"], ax0.residuals, ax0.adaptive)]
    ctx["banks"] = [dict(b, residuals=ctx["residuals"][b["first"]:b["first"] + b["size"]]) for b in base["banks"]]
    axes = []
    sig_scale = dict(zip(design.axes[0].chain.signals, fixed.signal_scales()))  # SI per integer
    for k, (ax, fax, a) in enumerate(zip(design.axes, fixed.axes, base["axes"])):
        terms = []
        for q in fax.residuals:
            for row, sig in zip(q.b, ax.chain.routes[q.name]):
                terms.append({"coef": list(row), "residual": q.name, "signal": sig,
                              "real": real_values(row, q.postshift, q.scale / sig_scale[sig]),
                              "note": a["terms"][len(terms)]["note"]})
        axes.append(dict(a, step_indent=" " * len(f"void {prefix}_{ax.name}_step("), range_lo=[i.lo_code[k] for i in fixed.inputs], range_hi=[i.hi_code[k] for i in fixed.inputs],
                         derived=[{"name": f"{d.name} = {d.role}({d.source})", "b": list(q.b[0]), "a": list(q.a),
                                   "post": q.postshift,
                                   "b_real": ("input-map term mantissas k 2^(31-post), codegen.discrete.qformats.q31_map"
                                              if q.kind == "map" else
                                              real_values(q.b[0], q.postshift, q.scale / sig_scale[d.source])),
                                   "a_real": "" if q.kind == "map" else real_values(q.a, q.postshift),
                                   "note": fd["note"]}
                                  for d, q, fd in zip(ax.chain.derived, fax.derived, a["derived"])],
                         terms=terms,
                         residuals=[{"name": q.name, "a": list(q.a), "post": q.postshift,
                                     "a_real": real_values(q.a, q.postshift),
                                     "threshold_real": "%.9g" % (t * q.scale), "note": fr["note"]}
                                    for q, t, fr in zip(fax.residuals, fax.thresholds, a["residuals"])],
                         range_lo_real=["%.9g" % (i.lo_code[k] * i.lsb) for i in fixed.inputs],
                         range_hi_real=["%.9g" % (i.hi_code[k] * i.lsb) for i in fixed.inputs],
                         thresholds=list(fax.thresholds),
                         noise_level=[f"UINT64_C({0 if v is None else v})"
                                      for v in (fax.noise_levels or (None,) * len(fax.residuals))],
                         adapt=[_adapt_row(u)[:3 if base["adaptive_rate"] else 2] for u in fax.adaptive],
                         adapt_post=[0 if u is None else u.postshift for u in fax.adaptive],
                         trim_limit=list(fax.trim_limits or (0,) * len(fax.residuals)),
                         trim_limit_note=["%.9g %s" % (t * q.scale, r["unit"])
                                          for t, q, r in zip(fax.trim_limits or (0,) * len(fax.residuals),
                                                             fax.residuals, base["residuals"])]))
    ctx["axes"] = axes
    ctx["sections"] = section_table(fixed)
    env = environment()
    files = {f"{prefix}.h": env.get_template("fixed/fdi_q31.h.j2").render(ctx),
             f"{prefix}.c": env.get_template("fixed/fdi_q31.c.j2").render(ctx),
             "Makefile": env.get_template("fixed/Makefile.j2").render(ctx),
             "design.json": design_json(design)}
    if report is not None:
        files["report.md"] = env.get_template("fixed/report_q31.md.j2").render(dict(ctx, **report))
    return files
