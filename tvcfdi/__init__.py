"""tvcfdi: the composition layer, the only package that imports every other.

The generator (:mod:`codegen`) derives, synthesises and renders the FDI; the
bench twin (:mod:`sim_harness.sim`) simulates the bench; the verifier
(:mod:`sim_harness.verify`) proves the C equal to its reference. This
package wires them into the workflows a user runs: the generation pipeline
(:mod:`tvcfdi.pipeline`), ``generate-firmware`` (:mod:`tvcfdi.fly_safe_firmware`),
``tvcfdi generate`` (:mod:`tvcfdi.model_firmware`), campaigns
(:mod:`tvcfdi.campaign`), re-identification (:mod:`tvcfdi.identification`),
simulation and verification commands, and the command line
(:mod:`tvcfdi.main`). See docs/architecture.md.
"""
