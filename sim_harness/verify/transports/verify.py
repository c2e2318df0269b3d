"""Equivalence through a transport: a simulated experiment's sensor streams
go to the FDI over the chosen link; the residuals and status words that come
back must be bit-identical to the direct host call and to the float32
Python reference (:func:`sim_harness.verify.reference.run_float32`)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from codegen.apps.fly_safe import fly_safe_design
from codegen.c.frame_layer import check_against_design
from codegen.config import load_config
from sim_harness.sim.simulator import simulate
from sim_harness.verify.reference import firmware_inputs, run_float32
from sim_harness.verify.transports.links import DirectTransport, open_transport


@dataclass
class Verification:
    run: object
    samples: int
    equal_reference: bool
    equal_direct: bool
    first_mismatch: int | None

    @property
    def bit_exact(self):
        """Every sample answered, bit-identical to both references; never on 0 samples."""
        return (self.samples > 0 and self.equal_reference and self.equal_direct
                and bool(self.run.received.all()))

    def report(self):
        r = self.run
        lines = [f"target {r.target}, transport {r.transport}: {self.samples} samples in {r.wall_s:.2f} s",
                 f"  bit-identical to the float32 reference: {'yes' if self.equal_reference else 'NO'}",
                 f"  bit-identical to the direct host call:  {'yes' if self.equal_direct else 'NO'}",
                 f"  samples answered: {int(r.received.sum())}/{self.samples}"]
        if self.first_mismatch is not None:
            lines.append(f"  first mismatch at sample {self.first_mismatch}")
        lines.append(f"  harness frames: {r.harness}")
        if r.device is not None:
            lines.append(f"  device frames:  {r.device}  (read by a stats request after the run: the counts"
                         " include the reset, the requests and their replies)")
        if r.lanes and len(r.lanes) > 1:
            for k, (h, d) in enumerate(zip(r.lanes, r.device_lanes or [None] * len(r.lanes))):
                lines.append(f"  lane {k}: harness {h}")
                if d is not None:
                    lines.append(f"          device  {d}")
        lines.append("EQUIVALENT" if self.bit_exact else "NOT EQUIVALENT")
        return "\n".join(lines)


def same_bits(res_a, st_a, res_b, st_b):
    """Row mask: residual bits and status words equal."""
    return ((np.asarray(res_a, np.float32).view(np.uint32) == np.asarray(res_b, np.float32).view(np.uint32))
            .all(axis=1) & (np.asarray(st_a) == np.asarray(st_b)).all(axis=1))


def check_route(transport, target):
    """Refuse a transport the target cannot use (the direct call runs on the host only)."""
    if transport == "direct" and target != "host":
        raise ValueError(f"--target {target} --transport direct: the direct transport calls the host "
                         "library; use --transport serial for the emulated Cortex-M7")


def verify_inputs(inputs, transport="direct", target="host", config=None, **options):
    """Run ``inputs`` (n, n_raw) through a transport and compare; at least one sample."""
    check_route(transport, target)
    if inputs.shape[0] == 0:
        raise ValueError("no samples to verify: an empty run proves nothing")
    cfg = load_config(config)
    design = fly_safe_design(cfg)
    spec = cfg.required("frames")
    check_against_design(spec, design)
    ref = run_float32(design, inputs)
    direct = DirectTransport(spec, design)
    try:
        d = direct.run(inputs)
        if transport == "direct":
            run = d
        else:
            t = open_transport(transport, spec, design, target=target, **options)
            try:
                run = t.run(inputs)
            finally:
                t.close()
    finally:
        direct.close()
    eq_ref = same_bits(run.residuals, run.status, ref.residuals, ref.status)
    eq_dir = same_bits(run.residuals, run.status, d.residuals, d.status)
    bad = ~(eq_ref & eq_dir)
    return Verification(run, int(inputs.shape[0]), bool(eq_ref.all()), bool(eq_dir.all()),
                        int(np.argmax(bad)) if bad.any() else None)


def verify(experiment="sine", scenario=None, transport="direct", target="host", duration=None, seed=0,
           config=None, **options):
    """Simulate ``experiment`` (with ``scenario`` faults) and :func:`verify_inputs`."""
    check_route(transport, target)
    design = fly_safe_design(load_config(config))
    log = simulate(config, experiment=experiment, scenario=scenario, seed=seed, duration=duration, progress=False)
    return verify_inputs(firmware_inputs(design, log), transport, target, config, **options)
