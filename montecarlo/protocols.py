"""Protocols: the schedule of temperatures and taps a scene runs through.

A protocol is a frozen, validated object that turns into a tuple of
``Stage`` s before it reaches a kernel. The temperature of a stage is the tap
amplitude in landscape energy units [epsilon].
"""

from __future__ import annotations

from dataclasses import dataclass

from landscape.checks import check_integer, check_real

__all__ = ["Stage", "Tapping", "PROTOCOLS"]


@dataclass(frozen=True)
class Stage:
    """``taps`` taps of ``steps_per_tap`` Monte Carlo steps at ``temperature`` [epsilon]."""

    temperature: float
    taps: int
    steps_per_tap: int


@dataclass(frozen=True, kw_only=True)
class Tapping:
    """Slow compaction at constant tap amplitude.

    Parameters
    ----------
    temperature : float
        Tap amplitude as a temperature [epsilon], finite and > 0.
    taps : int
        Number of taps, >= 1.
    steps_per_tap : int
        Monte Carlo steps per tap, >= 1.

    Examples
    --------
    >>> Tapping(temperature=1.0, taps=1000).stages()
    (Stage(temperature=1.0, taps=1000, steps_per_tap=1),)
    """

    temperature: float
    taps: int
    steps_per_tap: int = 1

    def __post_init__(self):
        object.__setattr__(self, "temperature", check_real("temperature", self.temperature, positive=True))
        object.__setattr__(self, "taps", check_integer("taps", self.taps, minimum=1))
        object.__setattr__(self, "steps_per_tap", check_integer("steps_per_tap", self.steps_per_tap, minimum=1))

    @property
    def total_taps(self) -> int:
        return self.taps

    def stages(self) -> tuple[Stage, ...]:
        """The schedule as temperature stages."""
        return (Stage(self.temperature, self.taps, self.steps_per_tap),)

    def to_dict(self) -> dict:
        return {"kind": "tapping", "temperature": self.temperature, "taps": self.taps,
                "steps_per_tap": self.steps_per_tap}


#: Protocol kinds by the name used in scene files.
PROTOCOLS = {"tapping": Tapping}
