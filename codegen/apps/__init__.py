"""Layer 4, applications: a configured system (its models, banks, specs and
defaults) on top of the generic generator. :mod:`.fly_safe`: the Fly Safe
TVC bench."""
