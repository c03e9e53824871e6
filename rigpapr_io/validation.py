"""The result type shared by the validators of every format."""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass
class Problem:
    severity: str  # "error" | "warning" | "info"
    where: str  # a prim path, a JSON pointer, an accessor index...
    message: str
    source: str = (
        "rigpapr"  # which check found it: "rigpapr", "UsdValidation", "gltf-validator", ...
    )

    def __str__(self) -> str:
        return f"{self.severity.upper():7s} [{self.source}] {self.where}: {self.message}"


@dataclass
class ValidationReport:
    path: str
    problems: list = field(default_factory=list)
    checks: dict = field(default_factory=dict)  # name -> measured figure (e.g. max skinning error)
    official: dict = field(default_factory=dict)
    """Each official validator of the format ("gltf-validator", "UsdValidation") -> None when it ran,
    else why it did not run."""

    @property
    def ok(self) -> bool:
        return not any(p.severity == "error" for p in self.problems)

    def error(self, where: str, message: str, source: str = "rigpapr") -> None:
        self.problems.append(Problem("error", where, message, source))

    def warning(self, where: str, message: str, source: str = "rigpapr") -> None:
        self.problems.append(Problem("warning", where, message, source))

    def official_not_run(self) -> dict:
        """The official validators that did not run -> why."""
        return {k: v for k, v in self.official.items() if v is not None}

    def not_run(self, validator: str, why: str, required: bool, asked_off: bool = False) -> None:
        """Record that official ``validator`` did not run: an error when ``required``, else a warning
        (none when the caller switched it off, ``asked_off``: then only ``official`` says so)."""
        self.official[validator] = why
        if required or not asked_off:
            (self.error if required else self.warning)(
                "", f"{validator} did not run: {why}", validator
            )

    def to_dict(self) -> dict:
        return {
            "path": self.path,
            "ok": self.ok,
            "checks": self.checks,
            "official": self.official,
            "problems": [vars(p) for p in self.problems],
        }
