"""Layer 2, from filters to shipped numbers: discretisation (Tustin, ZOH),
the coefficient program (:mod:`.coefficients`, the one owner of the shipped
coefficients), the signal chain, evaluation (thresholds, persistence,
decision logic), the firmware design and its fixed-point realisation (Q
formats, no C). Imports :mod:`codegen.fdi` and :mod:`codegen.config` only."""
