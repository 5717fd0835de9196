"""Protocols: the schedule of temperatures and taps a scene runs through.

A protocol is a frozen, validated object that turns into a tuple of
``Stage`` s before it reaches a kernel. The temperature of a stage is the tap
amplitude in landscape energy units [epsilon].

Cyclic shear is a tap in this model: one shear cycle (or one tap) is a burst
of ``steps_per_tap`` Monte Carlo steps at the temperature set by its
amplitude, so a cyclic-shear experiment (Pouliquen et al. 2003) is a
``Tapping`` (or ``Schedule``) whose "taps" count shear cycles.

With ``quench=True`` every tap ends with a zero-temperature relaxation to
rest before the sample, and the next tap starts from rest, as in tapping
experiments where the packing comes to rest between taps. The relaxation is
the zero-temperature limit of the same chain run until no proposal can be
accepted: each walker descends to the neighbouring site of strictly lower
energy until both neighbours are higher (a local minimum); at a local maximum
it goes left or right with probability 1/2, as the first proposal of the T = 0
chain would. It is not counted as exploration (it adds no steps). Equal
neighbouring energies (flat steps) do not count as downhill, so rest is
always reached.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

from _mesocompaction.checks import check_integer, check_real

from .schedules import log_spaced_taps, stage_ends

__all__ = ["Stage", "Tapping", "Annealing", "Jump", "Schedule", "PROTOCOLS"]


@dataclass(frozen=True)
class Stage:
    """``taps`` taps of ``steps_per_tap`` Monte Carlo steps at ``temperature`` [epsilon],
    each followed by a zero-temperature relaxation when ``quench``. ``labels`` names
    the stage for the results (e.g. its cycle and branch)."""

    temperature: float
    taps: int
    steps_per_tap: int
    quench: bool = False
    labels: tuple = ()


def _check_bool(name, value):
    if not isinstance(value, bool):
        raise TypeError(f"{name} must be True or False, got {value!r}")
    return value


def _check_temperatures(name, values, minimum=1):
    if isinstance(values, (str, bytes)) or not hasattr(values, "__iter__"):
        raise TypeError(f"{name} must be a sequence of temperatures, got {values!r}")
    values = tuple(check_real(f"{name}[{i}]", t, positive=True) for i, t in enumerate(values))
    if len(values) < minimum:
        raise ValueError(f"{name} must hold at least {minimum} temperatures, got {len(values)}")
    return values


class _Protocol:
    """Shared behaviour: totals, default samples and a JSON description."""

    kind = ""

    @property
    def total_taps(self) -> int:
        return sum(s.taps for s in self.stages())

    def default_samples(self) -> tuple[int, ...] | None:
        """Taps to sample when a scene gives none; None: log-spaced over the run."""
        return None

    def to_dict(self) -> dict:
        return {"kind": self.kind, **asdict(self)}

    def replace(self, **changes):
        """A copy with some fields changed, validated again."""
        fields = {k: v for k, v in self.to_dict().items() if k != "kind"}
        unknown = sorted(set(changes) - set(fields))
        if unknown:
            raise ValueError(f"{type(self).__name__} has no fields {unknown}; its fields: {sorted(fields)}")
        return type(self)(**{**fields, **changes})


@dataclass(frozen=True, kw_only=True)
class Tapping(_Protocol):
    """Slow compaction at constant tap amplitude.

    Parameters
    ----------
    temperature : float
        Tap amplitude as a temperature [epsilon], finite and > 0.
    taps : int
        Number of taps, >= 1.
    steps_per_tap : int
        Monte Carlo steps per tap, >= 1.
    quench : bool
        Relax every walker to rest at zero temperature after each tap.

    Examples
    --------
    >>> Tapping(temperature=1.0, taps=1000).stages()
    (Stage(temperature=1.0, taps=1000, steps_per_tap=1, quench=False, labels=()),)
    """

    kind = "tapping"
    temperature: float
    taps: int
    steps_per_tap: int = 1
    quench: bool = False

    def __post_init__(self):
        object.__setattr__(self, "temperature", check_real("temperature", self.temperature, positive=True))
        object.__setattr__(self, "taps", check_integer("taps", self.taps, minimum=1))
        object.__setattr__(self, "steps_per_tap", check_integer("steps_per_tap", self.steps_per_tap, minimum=1))
        _check_bool("quench", self.quench)

    def stages(self) -> tuple[Stage, ...]:
        return (Stage(self.temperature, self.taps, self.steps_per_tap, self.quench),)


@dataclass(frozen=True, kw_only=True)
class Schedule(_Protocol):
    """A general schedule: ``stages`` is a sequence of ``(temperature, taps)`` pairs.

    >>> Schedule(stages=[(1.0, 100), (0.5, 200)]).total_taps
    300
    """

    kind = "schedule"
    stages_: tuple = ()
    steps_per_tap: int = 1
    quench: bool = False

    def __init__(self, *, stages, steps_per_tap: int = 1, quench: bool = False):
        if isinstance(stages, (str, bytes)) or not hasattr(stages, "__iter__"):
            raise TypeError(f"stages must be a sequence of (temperature, taps) pairs, got {stages!r}")
        checked = []
        for i, pair in enumerate(stages):
            if not hasattr(pair, "__len__") or len(pair) != 2:
                raise ValueError(f"stages[{i}] must be a (temperature, taps) pair, got {pair!r}")
            checked.append((check_real(f"stages[{i}].temperature", pair[0], positive=True),
                            check_integer(f"stages[{i}].taps", pair[1], minimum=1)))
        if not checked:
            raise ValueError("stages must hold at least one (temperature, taps) pair")
        object.__setattr__(self, "stages_", tuple(checked))
        object.__setattr__(self, "steps_per_tap", check_integer("steps_per_tap", steps_per_tap, minimum=1))
        object.__setattr__(self, "quench", _check_bool("quench", quench))

    def __repr__(self):
        return f"Schedule(stages={list(self.stages_)}, steps_per_tap={self.steps_per_tap}, quench={self.quench})"

    def stages(self) -> tuple[Stage, ...]:
        return tuple(Stage(t, n, self.steps_per_tap, self.quench, (("stage", i),))
                     for i, (t, n) in enumerate(self.stages_))

    def default_samples(self):
        return stage_ends(self.stages())

    def to_dict(self) -> dict:
        return {"kind": self.kind, "stages": [list(s) for s in self.stages_],
                "steps_per_tap": self.steps_per_tap, "quench": self.quench}


@dataclass(frozen=True, kw_only=True)
class Annealing(_Protocol):
    """Amplitude ramped up through ``temperatures`` and back down, ``cycles`` times.

    Each cycle runs ``taps_per_temperature`` taps at every temperature of the
    ascending ramp (branch "up"), then at every temperature of the descending
    ramp without repeating the top (branch "down"). Results carry ``cycle`` (1 for
    the first) and
    ``branch`` along ``tap``; by default each stage is sampled at its end, the
    density the packing reached at that amplitude (Nowak et al. 1998).

    >>> p = Annealing(temperatures=[0.5, 1.0, 2.0], taps_per_temperature=100, cycles=2)
    >>> [(s.temperature, dict(s.labels)["branch"]) for s in p.stages()][:5]
    [(0.5, 'up'), (1.0, 'up'), (2.0, 'up'), (1.0, 'down'), (0.5, 'down')]
    """

    kind = "annealing"
    temperatures: tuple
    taps_per_temperature: int
    cycles: int = 1
    steps_per_tap: int = 1
    quench: bool = False

    def __post_init__(self):
        temps = _check_temperatures("temperatures", self.temperatures, minimum=2)
        if any(b <= a for a, b in zip(temps, temps[1:])):
            raise ValueError(f"temperatures must increase strictly (the ascending ramp), got {list(temps)}")
        object.__setattr__(self, "temperatures", temps)
        object.__setattr__(self, "taps_per_temperature",
                           check_integer("taps_per_temperature", self.taps_per_temperature, minimum=1))
        object.__setattr__(self, "cycles", check_integer("cycles", self.cycles, minimum=1))
        object.__setattr__(self, "steps_per_tap", check_integer("steps_per_tap", self.steps_per_tap, minimum=1))
        _check_bool("quench", self.quench)

    def stages(self) -> tuple[Stage, ...]:
        out = []
        for cycle in range(1, self.cycles + 1):  # counted from 1, as taps and DEM cycles are
            ramp = [(t, "up") for t in self.temperatures] + [(t, "down") for t in self.temperatures[-2::-1]]
            for t, branch in ramp:
                out.append(Stage(t, self.taps_per_temperature, self.steps_per_tap, self.quench,
                                 (("cycle", cycle), ("branch", branch))))
        return tuple(out)

    def default_samples(self):
        return stage_ends(self.stages())

    def to_dict(self) -> dict:
        d = super().to_dict()
        d["temperatures"] = list(self.temperatures)
        return d


@dataclass(frozen=True, kw_only=True)
class Jump(_Protocol):
    """A sudden change of amplitude: ``taps_before`` taps at ``temperature_before``,
    then ``taps_after`` taps at ``temperature_after`` (memory effects, Josserand et
    al. 2000). Default samples are log-spaced before the jump and log-spaced in the
    time since the jump after it.

    >>> Jump(temperature_before=0.5, temperature_after=1.0, taps_before=100, taps_after=50).total_taps
    150
    """

    kind = "jump"
    temperature_before: float
    temperature_after: float
    taps_before: int
    taps_after: int
    steps_per_tap: int = 1
    quench: bool = False

    def __post_init__(self):
        for name in ("temperature_before", "temperature_after"):
            object.__setattr__(self, name, check_real(name, getattr(self, name), positive=True))
        for name in ("taps_before", "taps_after", "steps_per_tap"):
            object.__setattr__(self, name, check_integer(name, getattr(self, name), minimum=1))
        _check_bool("quench", self.quench)

    def stages(self) -> tuple[Stage, ...]:
        return (Stage(self.temperature_before, self.taps_before, self.steps_per_tap, self.quench, (("stage", 0),)),
                Stage(self.temperature_after, self.taps_after, self.steps_per_tap, self.quench, (("stage", 1),)))

    def default_samples(self):
        before = log_spaced_taps(min(30, self.taps_before + 1), self.taps_before)
        after = log_spaced_taps(min(30, self.taps_after + 1), self.taps_after)
        return tuple(sorted(set(before) | {self.taps_before + t for t in after}))


#: Protocol kinds by the name used in scene files.
PROTOCOLS = {"tapping": Tapping, "schedule": Schedule, "annealing": Annealing, "jump": Jump}
