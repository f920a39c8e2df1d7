"""The certificate: every guarantee the build claims, how it was shown, and its margin.

A :class:`Claim` is one statement (for example "A_cl F ⊕ D ⊆ F") with the
method that decides it, a signed margin (≥ 0 means it holds, in the units the
method names) and a verdict.  Only sound methods may pass a claim: exact
support functions, sound upper bounds, or a construction that proves it.
Sampling never passes a claim.  A :class:`Certificate` collects the claims of
one build and says under which disturbance they hold.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from typing import Any


@dataclass(frozen=True)
class Claim:
    """One certified (or refuted) statement."""

    name: str
    statement: str
    method: str
    margin: float
    passed: bool
    detail: str = ""

    @classmethod
    def from_margin(
        cls, name: str, statement: str, method: str, margin: float, detail: str = ""
    ) -> Claim:
        """A claim that holds exactly when the sound margin is non-negative."""
        return cls(name, statement, method, float(margin), bool(margin >= 0.0), detail)


@dataclass(frozen=True)
class Certificate:
    """The claims of one build.

    ``disturbance`` names the disturbance set the claims hold under (for example
    ``"all d in D = box(0.2) on acceleration"``) or ``"none"`` when the claims hold
    only without disturbance, as in thesis mode.
    """

    mode: str
    disturbance: str
    claims: tuple[Claim, ...] = field(default_factory=tuple)
    notes: tuple[str, ...] = field(default_factory=tuple)

    @property
    def valid(self) -> bool:
        """True iff every claim passed."""
        return all(c.passed for c in self.claims)

    @property
    def robust(self) -> bool:
        """True iff the claims hold under every disturbance in D (not only d = 0)."""
        return self.valid and self.disturbance != "none"

    def summary(self) -> str:
        """One line: the verdict and the disturbance it holds under."""
        if not self.valid:
            failed = ", ".join(c.name for c in self.claims if not c.passed)
            return f"NOT CERTIFIED ({self.mode} mode): failed {failed}"
        if self.disturbance == "none":
            return f"certified WITHOUT disturbance only ({self.mode} mode)"
        return f"certified for {self.disturbance} ({self.mode} mode)"

    def lines(self) -> list[str]:
        """Plain-text rendering, one claim a line."""
        out = [self.summary()]
        for c in self.claims:
            mark = "PASS" if c.passed else "FAIL"
            out.append(f"  [{mark}] {c.statement}  (method: {c.method}; margin {c.margin:+.3e})")
            if c.detail:
                out.append(f"         {c.detail}")
        out.extend(f"  note: {n}" for n in self.notes)
        return out

    def to_dict(self) -> dict[str, Any]:
        return {
            "mode": self.mode,
            "disturbance": self.disturbance,
            "valid": self.valid,
            "claims": [asdict(c) for c in self.claims],
            "notes": list(self.notes),
        }

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Certificate:
        return cls(
            mode=str(data["mode"]),
            disturbance=str(data["disturbance"]),
            claims=tuple(Claim(**c) for c in data["claims"]),
            notes=tuple(data.get("notes", ())),
        )

    @classmethod
    def from_json(cls, text: str) -> Certificate:
        return cls.from_dict(json.loads(text))
