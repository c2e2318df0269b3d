"""The error of the model layer (a ``ValueError``: the CLI exits 2 on it)."""


class ModelError(ValueError):
    """A model that cannot be built as given: the message says what and where."""
