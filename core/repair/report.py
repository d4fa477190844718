"""What validation and repair found: :class:`Finding` and the two reports.

Findings carry input indices (triangle or vertex numbers of the arrays given to
``validate``/``repair``; -1 for elements that repair created) and up to three sample
locations in model units.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


#: what repair does about a finding
ACTIONS = ("merged", "dropped", "flipped", "fixed", "refused", "noted")
#: findings that do not stop a surface from being meshed as is
BENIGN = frozenset({"unused_vertices"})


@dataclass
class Finding:
    """One problem found in the surface.

    ``kind``: stable identifier (e.g. ``"holes"``); ``action``: what repair does about it, one of
    ``merged, dropped, flipped, fixed, refused, noted``; ``count``: how many elements (vertices,
    triangles, edges, holes, shells or pairs, as the message says); ``message``: one line;
    ``locations``: up to 3 sample points in model units; ``indices``: sample input indices
    (``index_kind`` says of what: ``"vertex"``, ``"triangle"``, or ``""``; -1 = created by repair).
    """

    kind: str
    action: str
    count: int
    message: str
    locations: list = field(default_factory=list)
    indices: list = field(default_factory=list)
    index_kind: str = ""

    def to_dict(self):
        """JSON-safe dict (plain floats, ints and strings)."""
        return {
            "kind": self.kind,
            "action": self.action,
            "count": int(self.count),
            "message": self.message,
            "locations": [[float(c) for c in p] for p in self.locations],
            "indices": [int(i) for i in self.indices],
            "index_kind": self.index_kind,
        }

    def line(self):
        return f"{self.action}: {self.message}"


@dataclass
class _Report:
    findings: list
    n_vertices_in: int
    n_triangles_in: int
    name: str | None = None

    def by_kind(self, kind):
        """The findings of one kind (a list, possibly empty)."""
        return [f for f in self.findings if f.kind == kind]

    @property
    def kinds(self):
        return [f.kind for f in self.findings]

    @property
    def refused(self):
        """The findings repair refuses to fix."""
        return [f for f in self.findings if f.action == "refused"]

    @property
    def repairable(self):
        """True when repair would succeed (nothing refused)."""
        return not self.refused

    def summary(self):
        """One line per finding, ``action: message``; one line saying so when there is none."""
        if not self.findings:
            pre = f"{self.name}: " if self.name else ""
            return f"{pre}no problems found ({self.n_vertices_in} vertices, {self.n_triangles_in} triangles)"
        return "\n".join(f.line() for f in self.findings)

    def _base_dict(self):
        return {
            "name": self.name,
            "n_vertices_in": int(self.n_vertices_in),
            "n_triangles_in": int(self.n_triangles_in),
            "repairable": self.repairable,
            "findings": [f.to_dict() for f in self.findings],
        }


@dataclass
class ValidationReport(_Report):
    """Result of :func:`validate`: the findings and what repair would do (with the same options)."""

    n_shells: int = 0
    n_solids: int = 0
    n_cavities: int = 0

    @property
    def ok(self):
        """True when the surface can be meshed as it is: only ``noted`` findings and unused
        vertices (which meshing ignores)."""
        return all(f.action == "noted" or f.kind in BENIGN for f in self.findings)

    def to_dict(self):
        d = self._base_dict()
        d.update(ok=self.ok, n_shells=int(self.n_shells), n_solids=int(self.n_solids), n_cavities=int(self.n_cavities))
        return d


@dataclass
class RepairReport(_Report):
    """Result of :func:`repair`: the findings with the action taken and the output sizes.

    ``triangle_source`` (m_out,) / ``vertex_source`` (n_out,): input index of every output
    triangle / vertex, -1 for those created (hole fills); not part of :meth:`to_dict`.
    """

    n_vertices_out: int = 0
    n_triangles_out: int = 0
    n_shells: int = 0
    n_solids: int = 0
    n_cavities: int = 0
    options: dict = field(default_factory=dict)
    triangle_source: np.ndarray = field(default=None, repr=False)
    vertex_source: np.ndarray = field(default=None, repr=False)

    @property
    def changed(self):
        """True when repair modified the surface (anything but notes)."""
        return any(f.action != "noted" for f in self.findings)

    def to_dict(self):
        d = self._base_dict()
        d.update(
            changed=self.changed,
            n_vertices_out=int(self.n_vertices_out),
            n_triangles_out=int(self.n_triangles_out),
            n_shells=int(self.n_shells),
            n_solids=int(self.n_solids),
            n_cavities=int(self.n_cavities),
            options={k: (v if isinstance(v, (bool, int, float, str)) or v is None else repr(v)) for k, v in self.options.items()},
        )
        return d
