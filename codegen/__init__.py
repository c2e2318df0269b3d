"""tvc-fdi: symbolic nullspace FDI synthesis and model-to-C generation for TVC actuators."""
from .model import FDIModel, ModelError, Parameter, Signal
from .synthesis import SynthesisError, synthesize
from .analysis import achievable_specs, fault_signature, decision_table
from .bank import FDIBank, ResidualFilter
from .model_file import load_model_file

__all__ = ["FDIModel", "ModelError", "Parameter", "Signal", "SynthesisError", "synthesize",
           "achievable_specs", "fault_signature", "decision_table", "FDIBank", "ResidualFilter",
           "load_model_file"]
