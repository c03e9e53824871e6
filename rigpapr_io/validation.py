"""The result type shared by the validators of every format."""
from __future__ import annotations

from dataclasses import dataclass, field


@dataclass
class Problem:
    severity: str  # "error" | "warning" | "info"
    where: str  # a prim path, a JSON pointer, an accessor index...
    message: str
    source: str = "rigpapr"  # which check found it: "rigpapr", "UsdValidation", "gltf-validator", ...

    def __str__(self) -> str:
        return f"{self.severity.upper():7s} [{self.source}] {self.where}: {self.message}"


@dataclass
class ValidationReport:
    path: str
    problems: list = field(default_factory=list)
    checks: dict = field(default_factory=dict)  # name -> measured figure (e.g. max skinning error)

    @property
    def ok(self) -> bool:
        return not any(p.severity == "error" for p in self.problems)

    def error(self, where: str, message: str, source: str = "rigpapr") -> None:
        self.problems.append(Problem("error", where, message, source))

    def warning(self, where: str, message: str, source: str = "rigpapr") -> None:
        self.problems.append(Problem("warning", where, message, source))

    def to_dict(self) -> dict:
        return {"path": self.path, "ok": self.ok, "checks": self.checks,
                "problems": [vars(p) for p in self.problems]}
