"""tvc-fdi: symbolic nullspace FDI synthesis and model-to-C generation for TVC actuators."""
from codegen.fdi.analysis import achievable_specs, decision_table, fault_signature
from codegen.fdi.approximate import afd_synthesize
from codegen.fdi.bank import FDIBank, ResidualFilter
from codegen.fdi.model import FDIModel, ModelError, Parameter, Signal
from codegen.fdi.model_file import load_model_file
from codegen.fdi.model_matching import amm_synthesize, emm_synthesize
from codegen.fdi.synthesis import SynthesisError, synthesize

__all__ = ["FDIModel", "ModelError", "Parameter", "Signal", "SynthesisError", "synthesize",
           "afd_synthesize", "emm_synthesize", "amm_synthesize",
           "achievable_specs", "fault_signature", "decision_table", "FDIBank", "ResidualFilter",
           "load_model_file"]
