"""A campaign's trials grouped per fault: the faults of one label in the cases
of one base name (a swept case ``NAME@VALUE`` and its siblings, or one
unswept case), by the magnitude each case wrote.

The key of a group is its label, or ``CASE/LABEL`` when several cases hold
faults of that label (as ``min_detectable`` names them).
"""
from __future__ import annotations

from dataclasses import dataclass, field


@dataclass
class FaultGroup:
    """The trials of one fault label in the cases of one base name."""

    base: str
    label: str
    signal: str
    unit: str
    axes: set = field(default_factory=set)
    banks: set = field(default_factory=set)
    trials: dict = field(default_factory=dict)     # magnitude as written (or None) -> [fault records]

    @property
    def magnitudes(self):
        """The magnitudes, ascending (None, a stuck fault's, first)."""
        return sorted(self.trials, key=lambda m: (m is not None, m if m is not None else 0.0))


def fault_groups(campaign, rows):
    """``{key: FaultGroup}`` of the ok rows of ``campaign``'s cases, keys sorted."""
    base = {c.name: c.base or c.name for c in campaign.cases}
    groups = {}
    for r in rows:
        if not r["ok"] or r["case"] not in base:
            continue
        for f in r["faults"]:
            g = groups.setdefault((base[r["case"]], f["label"]),
                                  FaultGroup(base[r["case"]], f["label"], f["signal"], f.get("unit") or ""))
            g.axes.add(f["axis"])
            if f["bank"]:
                g.banks.add(f["bank"])
            g.trials.setdefault(f.get("magnitude"), []).append(f)
    labels = [label for _, label in groups]
    return {(label if labels.count(label) == 1 else f"{b}/{label}"): g
            for (b, label), g in sorted(groups.items())}
