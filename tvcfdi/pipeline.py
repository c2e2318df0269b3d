"""The one generation pipeline: a configuration and its residual banks ->
a verified C project. ``generate-firmware`` is it applied to the Fly Safe
bench; ``tvcfdi generate`` to a user's model.

1. design (:func:`codegen.discrete.design.design_firmware`), then the
   backend's realisation of it (:mod:`tvcfdi.backends`: float32 or q31);
2. render the backend's C into a stage directory beside ``out``
   (:mod:`codegen.c.output`);
3. build the host shared library (gcc) and, when installed, the Cortex-M7 object;
4. verify on the caller's cases (``cases(design)`` -> ``[(name, SI inputs)]``):
   the C bit-identical to the backend's reference, within
   :data:`~codegen.c.build_rules.ACCURACY_LIMIT` of each threshold of float64,
   and what else the backend accepts on (:meth:`~tvcfdi.backends.Backend.accept`);
   then the caller's ``check``;
5. write the report, and only then replace ``out``: any failure leaves it untouched.
"""
from __future__ import annotations

from pathlib import Path

from codegen.c.build import build_host, build_m7, config_name
from codegen.c.common import write
from codegen.c.float32 import signal_units
from codegen.c.output import staged_output
from codegen.discrete.design import design_firmware
from tvcfdi.backends import Summary, backend


def generate(config, banks, out, *, cases, arith="float32", settings=None, raw_inputs=(), app_files=None,
             derivations=None, tool="generate-firmware", check=None, log=print):
    """Design, render, build, verify, then replace ``out`` (see the module
    docstring); returns a :class:`~tvcfdi.backends.Summary`.

    ``banks``: ``{axis: {bank: FDIBank}}``; ``settings``/``raw_inputs``/``derivations``:
    as :func:`~codegen.discrete.design.design_firmware`; ``app_files``: the
    application's own files (:func:`codegen.c.float32.render`); ``tool``:
    the command the files name; ``check(summary, case_inputs)``: extra
    verification after the equivalence, returns report variables or raises
    :class:`~codegen.c.build.FirmwareError`."""
    arithmetic = backend(arith)
    design = design_firmware(config, banks=banks, settings=settings, raw_inputs=raw_inputs,
                             derivations=derivations)
    realisation = arithmetic.realise(design, config)
    units = signal_units(banks)
    cfg_name = config_name(config)
    files = arithmetic.render(realisation, cfg_name, units, tool=tool, app_files=app_files)
    prefix = next(n for n in files if n.endswith(".c") and not n.endswith(("_replay.c", "_update.c")))[:-2]
    with staged_output(out, tool) as tmp:
        write(files, tmp)
        log(f"rendered {len(files)} files; building")
        lib = build_host(tmp, prefix)
        m7, state = build_m7(tmp, prefix)
        inputs = cases(design)
        summary = Summary(arithmetic, realisation, files, Path(out).resolve(), m7, state)
        log(f"equivalence check: {arith} C vs its reference vs float64 on simulated runs")
        library = arithmetic.library(lib, realisation, prefix)
        summary.cases = [arithmetic.compare(realisation, library, x, name) for name, x in inputs]
        arithmetic.accept(summary, inputs)
        if check is not None:
            summary.checked = check(summary, inputs) or {}
        files = arithmetic.render(realisation, cfg_name, units, tool=tool, app_files=app_files,
                                  report=dict(arithmetic.report_vars(summary), **summary.checked))
        (tmp / "report.md").write_text(files["report.md"])
        summary.files = files
    return summary
