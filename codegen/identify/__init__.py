"""Parameter identification from bench logs: the estimators (Eq. 2, Eq. 4)
and their outputs (the identified TOML table, the report). Imports only
:mod:`codegen.config`."""
