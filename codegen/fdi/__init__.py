"""Layer 1, FDI design in continuous time: symbolic models (and their TOML
format), polynomial matrices, the nullspace, residual filters and banks,
synthesis (exact, approximate, model matching) and detectability analysis.
Imports only :mod:`codegen.config`."""
