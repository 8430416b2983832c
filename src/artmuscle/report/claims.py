"""Claims: one thesis statement set beside our number, with an honest verdict.

A :class:`Claim` is one row of the report's opening table::

    experiment | thesis claim (number, figure) | artmuscle result | agrees? | why not

A claim that does not agree must say why (a different parameter set, an unmodelled effect,
an ambiguity of the text) and point to the MODEL.md ``[choice]`` involved: constructing a
disagreeing claim without a reason raises :class:`~artmuscle.errors.ConfigError`, so the
table cannot silently show an unexplained mismatch.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

from artmuscle.errors import ConfigError


@dataclass(frozen=True)
class Claim:
    """One thesis claim and our result.

    Attributes:
        claim: what is compared (e.g. "max hand speed, Case II").
        thesis: the thesis's number or statement with its figure/table (e.g.
            "4.1 m/s (Fig. 5.12)").
        ours: our result, formatted with its unit.
        agrees: whether our result supports the thesis's statement.
        why_not: required when ``agrees`` is false: the reason, naming the MODEL.md
            [choice] or the unmodelled effect; optional context otherwise.
    """

    claim: str
    thesis: str
    ours: str
    agrees: bool
    why_not: str = ""

    def __post_init__(self) -> None:
        for field in ("claim", "thesis", "ours"):
            if not str(getattr(self, field)).strip():
                raise ConfigError(f"Claim.{field} must be a non-empty text; got "
                                  f"{getattr(self, field)!r}")
        if not self.agrees and not self.why_not.strip():
            raise ConfigError(f"Claim {self.claim!r} disagrees with the thesis "
                              f"({self.thesis} vs {self.ours}) but gives no why_not: say "
                              "which MODEL.md [choice] or unmodelled effect explains it")

    def to_json(self) -> dict:
        """The CLI's claim document: ``claim``, ``thesis``, ``ours``, ``agrees``, ``why_not``."""
        return asdict(self)


def _fmt(value: float, digits: int) -> str:
    if not math.isfinite(value):
        return "not reached"
    return f"{value:.{digits}g}"


def number_claim(claim: str, thesis_value: float, ours_value: float, unit: str,
                 source: str, *, rel_tol: float = 0.1, abs_tol: float = 0.0,
                 why_not: str = "", digits: int = 3) -> Claim:
    """A claim on a number: agrees when ``|ours - thesis| <= max(rel_tol |thesis|, abs_tol)``.

    Args:
        claim: what is compared.
        thesis_value: the thesis's number, in ``unit``.
        ours_value: ours, in ``unit`` (``nan``/``inf`` never agrees).
        unit: unit shown after both numbers.
        source: thesis figure/table/equation (e.g. "Fig. 5.12").
        rel_tol, abs_tol: agreement band.
        why_not: the reason when they differ (required then).
    """
    ok = math.isfinite(ours_value) and abs(ours_value - thesis_value) <= max(
        rel_tol * abs(thesis_value), abs_tol)
    band = f"±{rel_tol:.0%}" if abs_tol == 0.0 else f"±max({rel_tol:.0%}, {abs_tol:g} {unit})"
    return Claim(claim=claim, thesis=f"{_fmt(thesis_value, digits)} {unit} ({source})",
                 ours=f"{_fmt(ours_value, digits)} {unit} (agreement band {band})",
                 agrees=ok, why_not="" if ok else why_not)


def bound_claim(claim: str, thesis_text: str, ours_value: float, unit: str, *,
                lower: float | None = None, upper: float | None = None,
                why_not: str = "", digits: int = 3, text: str = "") -> Claim:
    """A claim that our number lies in ``[lower, upper]`` (a qualitative thesis statement
    turned into a checkable band, stated in ``thesis_text``); ``text``, when given, is shown
    after the judged number (the other robot's number, re-runs)."""
    ok = math.isfinite(ours_value) and (lower is None or ours_value >= lower) and (
        upper is None or ours_value <= upper)
    ours = f"{_fmt(ours_value, digits)} {unit}" + (f" ({text})" if text else "")
    return Claim(claim=claim, thesis=thesis_text, ours=ours, agrees=ok,
                 why_not="" if ok else why_not)


def statement_claim(claim: str, thesis_text: str, ours_text: str, agrees: bool, *,
                    why_not: str = "") -> Claim:
    """A qualitative claim whose verdict the experiment computed (e.g. ``a > b``)."""
    return Claim(claim=claim, thesis=thesis_text, ours=ours_text, agrees=bool(agrees),
                 why_not="" if agrees else why_not)


#: The two 2-DoF robots every arm row is measured on: the thesis's tables (eq. 3.5) and the
#: thesis author's own model code (MODEL.md 9), which made the thesis's simulated figures.
MODELS = ("thesis_arm_2dof", "author_code_2dof")


def models_claim(claim: str, thesis_value: float, ours: dict[str, float], unit: str,
                 source: str, *, judge: str = "author_code_2dof", rel_tol: float = 0.15,
                 why_not: str = "", extra: str = "", digits: int = 3) -> Claim:
    """A number measured on both 2-DoF robots, judged on one of them.

    The verdict is the :func:`number_claim` band on ``ours[judge]`` (by default the author's
    model, the one behind the thesis's simulated figures); the other robot's number is shown
    beside it, and ``extra`` (re-run numbers that explain a gap) follows in the result text.

    Args:
        ours: ``{robot name: value in unit}`` (both of :data:`MODELS`, or a subset).
        judge: the robot whose number is judged.
    """
    base = number_claim(claim, thesis_value, ours[judge], unit, source, rel_tol=rel_tol,
                        why_not=why_not or "-", digits=digits)
    text = "; ".join(f"{name}: {_fmt(v, digits)} {unit}" for name, v in ours.items())
    text += f" (judged on {judge}, band ±{rel_tol:.0%})"
    if extra:
        text += f"; {extra}"
    return Claim(claim=claim, thesis=base.thesis, ours=text, agrees=base.agrees,
                 why_not="" if base.agrees else why_not)
